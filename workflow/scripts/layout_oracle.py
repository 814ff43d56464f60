"""Snakemake script for rule `layout_oracle`: the oracle on every layout-study episode."""

import sys

snakemake = globals()["snakemake"]  # injected by Snakemake's `script:` directive
sys.stdout = sys.stderr = open(snakemake.log[0], "w", buffering=1)

from ectlab.layout_study.pipeline import oracle_summary  # noqa: E402

print(oracle_summary(list(snakemake.input), snakemake.output[0], snakemake.params.min_rate).to_string(index=False))
