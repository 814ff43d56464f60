"""Snakemake script for rule `stress_table`."""

from ectlab.run.job import job

snakemake = job(globals())  # threads, fd-level log capture (ectlab.run.job)

from ectlab.eval.pipeline import stress_table  # noqa: E402
from ectlab.report.table_writers import write_frame  # noqa: E402

write_frame(stress_table(list(snakemake.input.records), list(snakemake.input.episodes)), **snakemake.output,
            label="tab:stress_probe")
