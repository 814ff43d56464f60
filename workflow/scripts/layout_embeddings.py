"""Snakemake script for rule `layout_embeddings`."""

import os
import sys

snakemake = globals()["snakemake"]  # injected by Snakemake's `script:` directive
os.environ["OMP_NUM_THREADS"] = str(snakemake.threads)
sys.stdout = sys.stderr = open(snakemake.log[0], "w", buffering=1)

from ectlab.layout_study.pipeline import layout_embeddings  # noqa: E402

texts = layout_embeddings(list(snakemake.input), snakemake.output[0])
print(f"{len(texts)} instruction texts embedded")
