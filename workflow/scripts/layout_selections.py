"""Snakemake script for rule `layout_selections`: the fixed-budget demo selections."""

import sys

snakemake = globals()["snakemake"]  # injected by Snakemake's `script:` directive
sys.stdout = sys.stderr = open(snakemake.log[0], "w", buffering=1)

from ectlab.layout_study.budgets import write_selections  # noqa: E402

p = snakemake.params
files = list(snakemake.input)
keys = [(t, lay) for t in p.tasks for lay in p.layouts]
doc = write_selections(dict(zip(keys, files)), snakemake.output[0], budget=p.budget, seed=p.seed)
print({s: sum(len(v) for v in d.values()) for s, d in doc["selections"].items()}, "excluded:", doc["excluded_layouts"])
