"""Snakemake script for the `paper_table_*` rules: one paper table from the records / labels."""

from ectlab.run.job import job

snakemake = job(globals())  # threads, fd-level log capture (ectlab.run.job)

from ectlab.report.tables import make_table  # noqa: E402

out = snakemake.output
df = make_table(snakemake.params.table, outputs={"csv": out.csv, "md": out.md, "tex": out.tex},
                records=list(snakemake.input.records), labels=list(snakemake.input.labels),
                **snakemake.params.options)
print(df.to_string(index=False))
