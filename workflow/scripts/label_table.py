"""Snakemake script for rule `label_table`."""

import sys

snakemake = globals()["snakemake"]  # injected by Snakemake's `script:` directive
sys.stdout = sys.stderr = open(snakemake.log[0], "w", buffering=1)

from ectlab.eval.pipeline import label_agreement_table, label_share_table, label_threeway_table  # noqa: E402
from ectlab.tables import to_latex, to_markdown  # noqa: E402

files = list(snakemake.input)
out = snakemake.output
for df, csv, md, tex, name in (
        (label_share_table(files), out.csv, out.md, None, "behaviour_labels"),
        (label_threeway_table(files), out.threeway_csv, out.threeway_md, out.threeway_tex, "label_threeway"),
        (label_agreement_table(files), out.agreement_csv, out.agreement_md, out.agreement_tex, "label_agreement")):
    df.to_csv(csv, index=False)
    with open(md, "w", encoding="utf-8") as fh:
        fh.write(to_markdown(df, floatfmt=".3f"))
    if tex:
        with open(tex, "w", encoding="utf-8") as fh:
            fh.write(to_latex(df, floatfmt=".3f", label=f"tab:{name}"))
    print(df.to_string(index=False))
