"""Snakemake script for rule `label_table`."""

import sys

snakemake = globals()["snakemake"]  # injected by Snakemake's `script:` directive
sys.stdout = sys.stderr = open(snakemake.log[0], "w", buffering=1)

from ectlab.eval.pipeline import label_agreement_table, label_share_table, label_threeway_table  # noqa: E402
from ectlab.tables import to_markdown  # noqa: E402

files = list(snakemake.input)
out = snakemake.output
for df, csv, md in ((label_share_table(files), out.csv, out.md),
                    (label_threeway_table(files), out.threeway_csv, out.threeway_md),
                    (label_agreement_table(files), out.agreement_csv, out.agreement_md)):
    df.to_csv(csv, index=False)
    with open(md, "w", encoding="utf-8") as fh:
        fh.write(to_markdown(df, floatfmt=".3f"))
    print(df.to_string(index=False))
