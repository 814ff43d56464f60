"""Snakemake script for rule `scenes_figure`: one rendered scene per task."""

from ectlab.run.job import job

snakemake = job(globals())  # threads, fd-level log capture (ectlab.run.job)

from ectlab.data.figures import scenes_figure  # noqa: E402

scenes_figure(list(snakemake.input), snakemake.output[0])
