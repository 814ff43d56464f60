"""Snakemake script for rule `external_table`."""

from ectlab.run.job import job

snakemake = job(globals())  # threads, fd-level log capture (ectlab.run.job)

from ectlab.eval.external import external_table  # noqa: E402
from ectlab.report.table_writers import write_frame  # noqa: E402

write_frame(external_table(list(snakemake.input)), **snakemake.output)
