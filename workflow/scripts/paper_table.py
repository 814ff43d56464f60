"""Snakemake script for the `paper_table_*` rules: one paper table from the records / labels."""

import sys

snakemake = globals()["snakemake"]  # injected by Snakemake's `script:` directive
sys.stdout = sys.stderr = open(snakemake.log[0], "w", buffering=1)

from ectlab.paper_tables import make_table  # noqa: E402

out = snakemake.output
df = make_table(snakemake.params.table, outputs={"csv": out.csv, "md": out.md, "tex": out.tex},
                records=list(snakemake.input.records), labels=list(snakemake.input.labels),
                **snakemake.params.options)
print(df.to_string(index=False))
