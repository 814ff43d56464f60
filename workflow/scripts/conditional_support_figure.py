"""Snakemake script for rule `conditional_support_figure`."""

from ectlab.run.job import job

snakemake = job(globals())  # threads, fd-level log capture (ectlab.run.job)

from ectlab.data.counterparts import load_summaries  # noqa: E402
from ectlab.data.figures import conditional_support_figure  # noqa: E402

conditional_support_figure(load_summaries(list(snakemake.input)), snakemake.output[0])
