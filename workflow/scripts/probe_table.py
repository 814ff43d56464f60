"""Snakemake script for rule `probe_table`."""

from ectlab.run.job import job

snakemake = job(globals())  # threads, fd-level log capture (ectlab.run.job)

from ectlab.eval.probes import probe_label_table  # noqa: E402
from ectlab.report.table_writers import write_frame  # noqa: E402

write_frame(probe_label_table(list(snakemake.input), dict(snakemake.params.trained_tasks)), **snakemake.output,
            label="tab:probe_labels")
