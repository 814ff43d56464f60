"""Snakemake script for rule `counterpart_separability`: can the t = 0 agent view tell each
construction's branch from the original's? (CSV + Markdown)."""

from ectlab.run.job import job

snakemake = job(globals())  # threads, fd-level log capture (ectlab.run.job)

from ectlab.data.separability import separability_table  # noqa: E402
from ectlab.report.table_writers import write_frame  # noqa: E402

write_frame(separability_table(snakemake.input[0], alpha=snakemake.params.alpha), **snakemake.output)
