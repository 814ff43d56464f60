"""Snakemake script for rule `stress_table`."""

import sys

snakemake = globals()["snakemake"]  # injected by Snakemake's `script:` directive
sys.stdout = sys.stderr = open(snakemake.log[0], "w", buffering=1)

from ectlab.eval.pipeline import stress_table  # noqa: E402
from ectlab.tables import to_latex, to_markdown  # noqa: E402

df = stress_table(list(snakemake.input.records), list(snakemake.input.episodes))
df.to_csv(snakemake.output.csv, index=False)
with open(snakemake.output.md, "w", encoding="utf-8") as fh:
    fh.write(to_markdown(df, floatfmt=".3f"))
with open(snakemake.output.tex, "w", encoding="utf-8") as fh:
    fh.write(to_latex(df, floatfmt=".3f", label="tab:stress_probe"))
print(df.to_string(index=False))
