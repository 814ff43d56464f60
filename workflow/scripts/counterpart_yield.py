"""Snakemake script for rule `counterpart_yield`: yield by suite x transform (CSV + Markdown)."""

from ectlab.run.job import job

snakemake = job(globals())  # threads, fd-level log capture (ectlab.run.job)

from ectlab.data.counterparts import load_summaries, yield_table  # noqa: E402
from ectlab.report.table_writers import write_frame  # noqa: E402

write_frame(yield_table(load_summaries(list(snakemake.input))), **snakemake.output)
