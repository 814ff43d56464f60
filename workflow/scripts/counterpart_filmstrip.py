"""Snakemake script for rule `counterpart_filmstrip`."""

from ectlab.run.job import job

snakemake = job(globals())  # threads, fd-level log capture (ectlab.run.job)

from ectlab.data.figures import counterpart_filmstrip  # noqa: E402

counterpart_filmstrip(list(zip(snakemake.input.demos, snakemake.input.counterparts)), snakemake.output[0])
