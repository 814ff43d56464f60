"""Snakemake script for rule `training_curves`."""

from ectlab.run.job import job

snakemake = job(globals())  # threads, fd-level log capture (ectlab.run.job)

from ectlab.data.figures import training_curves  # noqa: E402

training_curves(list(snakemake.input), snakemake.output[0])
