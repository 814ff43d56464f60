"""Snakemake script for rule `layout_table`: the beyond_libero table of the layout study."""

import sys

snakemake = globals()["snakemake"]  # injected by Snakemake's `script:` directive
sys.stdout = sys.stderr = open(snakemake.log[0], "w", buffering=1)

from ectlab.layout_study.tables import write_layout_table  # noqa: E402

out = snakemake.output
df = write_layout_table(list(snakemake.input.records), list(snakemake.input.policies), out.csv, out.md, out.tex,
                        alpha=snakemake.params.alpha)
print(df.to_string(index=False))
