"""Snakemake script for rule `layout_selections`: the fixed-budget demo selections."""

from ectlab.run.job import job

snakemake = job(globals())  # threads, fd-level log capture (ectlab.run.job)

from ectlab.layout_study.budgets import write_selections  # noqa: E402

p = snakemake.params
files = list(snakemake.input)
keys = [(t, lay) for t in p.tasks for lay in p.layouts]
doc = write_selections(dict(zip(keys, files)), snakemake.output[0], budget=p.budget, seed=p.seed)
print({s: sum(len(v) for v in d.values()) for s, d in doc["selections"].items()}, "excluded:", doc["excluded_layouts"])
