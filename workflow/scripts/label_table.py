"""Snakemake script for rule `label_table`."""

from ectlab.run.job import job

snakemake = job(globals())  # threads, fd-level log capture (ectlab.run.job)

from ectlab.eval.pipeline import label_agreement_table, label_share_table, label_threeway_table  # noqa: E402
from ectlab.report.table_writers import write_frame  # noqa: E402

files, out, alpha = list(snakemake.input), snakemake.output, snakemake.params.alpha
write_frame(label_share_table(files, alpha=alpha), out.csv, out.md)
write_frame(label_threeway_table(files, alpha=alpha), out.threeway_csv, out.threeway_md, out.threeway_tex, label="tab:label_threeway")
write_frame(label_agreement_table(files), out.agreement_csv, out.agreement_md, out.agreement_tex,
            label="tab:label_agreement")
