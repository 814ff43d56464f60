"""Snakemake script for rule `data_subsets`: nested per-task subsets of the original demos."""

import sys

snakemake = globals()["snakemake"]  # injected by Snakemake's `script:` directive
sys.stdout = sys.stderr = open(snakemake.log[0], "w", buffering=1)

from ectlab.training.subsets import write_subsets  # noqa: E402

p = snakemake.params
out = write_subsets(list(snakemake.input), snakemake.output[0], p.scales, p.demos_per_task, p.seed,
                    heldout_per_task=p.heldout_per_task)
for scale, per_file in out.items():
    print(scale, sum(len(v) for v in per_file.values()), "demos")
