"""Snakemake script for rule `layout_probe_table`: the offline layout probe of the study's models."""

from ectlab.run.job import job

snakemake = job(globals())  # threads, fd-level log capture (ectlab.run.job)

from ectlab.layout_study.probe import write_probe_table  # noqa: E402

p, out = snakemake.params, snakemake.output
df = write_probe_table(list(snakemake.input.policies), snakemake.input.selections, snakemake.input.embeddings,
                       out.csv, out.md, selection=p.selection, times=list(p.times), seed=p.seed)
print(df.to_string(index=False))
