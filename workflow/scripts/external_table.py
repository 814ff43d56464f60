"""Snakemake script for rule `external_table`."""

import sys

snakemake = globals()["snakemake"]  # injected by Snakemake's `script:` directive
sys.stdout = sys.stderr = open(snakemake.log[0], "w", buffering=1)

from ectlab.eval.external import external_table  # noqa: E402
from ectlab.tables import to_markdown  # noqa: E402

df = external_table(list(snakemake.input))
df.to_csv(snakemake.output.csv, index=False)
with open(snakemake.output.md, "w", encoding="utf-8") as fh:
    fh.write(to_markdown(df, floatfmt=".3f"))
print(df.to_string(index=False))
