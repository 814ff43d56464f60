"""Snakemake script for rule `oracle_check`."""

import sys

snakemake = globals()["snakemake"]  # injected by Snakemake's `script:` directive
sys.stdout = sys.stderr = open(snakemake.log[0], "w", buffering=1)

import pandas as pd  # noqa: E402

from ectlab.eval.pipeline import BrokenCellError, check_oracle, oracle_table  # noqa: E402
from ectlab.tables import to_markdown  # noqa: E402

rows = pd.concat([pd.read_csv(p) for p in snakemake.input], ignore_index=True)
df = oracle_table(rows.to_dict("records"))
df.to_csv(snakemake.output.csv, index=False)
with open(snakemake.output.md, "w", encoding="utf-8") as fh:
    fh.write(to_markdown(df, floatfmt=".3f"))
print(df.to_string(index=False))
try:
    check_oracle(df, snakemake.params.min_rate)
except BrokenCellError as exc:
    print(f"ectlab: {exc}")
    sys.__stderr__.write(f"ectlab: {exc}\n")
    raise SystemExit(1)
