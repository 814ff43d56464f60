"""Snakemake script for rule `labels`."""

import os
import sys

snakemake = globals()["snakemake"]  # injected by Snakemake's `script:` directive
os.environ["OMP_NUM_THREADS"] = str(snakemake.threads)
sys.stdout = sys.stderr = open(snakemake.log[0], "w", buffering=1)

from ectlab.eval.pipeline import label_model_suite  # noqa: E402

p = snakemake.params
print(label_model_suite(records_path=snakemake.input.records, demo_files=list(snakemake.input.demos),
                        out_path=snakemake.output[0], max_per_task=p.max_per_task, metric=p.metric,
                        trained_tasks=list(p.trained_tasks)))
