"""Snakemake script for rule `validation_table`."""

import os
import sys

snakemake = globals()["snakemake"]  # injected by Snakemake's `script:` directive
log = open(snakemake.log[0], "w", buffering=1)
os.dup2(log.fileno(), 1)
os.dup2(log.fileno(), 2)
sys.stdout = sys.stderr = log

from ectlab.tables import to_markdown  # noqa: E402
from ectlab.training.validation import validation_figure, validation_table  # noqa: E402

paths = list(snakemake.input)
df = validation_table(paths)
df.to_csv(snakemake.output.csv, index=False)
with open(snakemake.output.md, "w", encoding="utf-8") as fh:
    fh.write(to_markdown(df, floatfmt=".3f"))
validation_figure(paths, snakemake.output.png)
