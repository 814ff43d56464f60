"""Snakemake script for rule `layout_table`: the beyond_libero table of the layout study."""

from ectlab.run.job import job

snakemake = job(globals())  # threads, fd-level log capture (ectlab.run.job)

from ectlab.layout_study.tables import write_layout_table  # noqa: E402

out = snakemake.output
df = write_layout_table(list(snakemake.input.records), list(snakemake.input.policies), out.csv, out.md, out.tex,
                        alpha=snakemake.params.alpha)
print(df.to_string(index=False))
