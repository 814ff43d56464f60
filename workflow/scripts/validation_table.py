"""Snakemake script for rule `validation_table`."""

from ectlab.run.job import job

snakemake = job(globals())  # threads, fd-level log capture (ectlab.run.job)

from ectlab.report.table_writers import write_frame  # noqa: E402
from ectlab.training.validation import validation_figure, validation_table  # noqa: E402

paths, out = list(snakemake.input), snakemake.output
write_frame(validation_table(paths), out.csv, out.md, echo=False)
validation_figure(paths, out.png)
