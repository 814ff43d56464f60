"""Snakemake script for rule `demo_stats`: per-task demo statistics as CSV + Markdown."""

from ectlab.run.job import job

snakemake = job(globals())  # threads, fd-level log capture (ectlab.run.job)

from ectlab.data.demos import demo_stats_table  # noqa: E402
from ectlab.report.table_writers import write_frame  # noqa: E402

write_frame(demo_stats_table(list(snakemake.input)), **snakemake.output)
