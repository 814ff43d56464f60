"""Snakemake script for rule `layout_episodes`: stored episodes of one layout-study cell."""

import os
import sys

snakemake = globals()["snakemake"]  # injected by Snakemake's `script:` directive
os.environ["OMP_NUM_THREADS"] = str(snakemake.threads)
sys.stdout = sys.stderr = open(snakemake.log[0], "w", buffering=1)

from ectlab.eval.cells import save_episodes  # noqa: E402
from ectlab.layout_study.cells import make_layout_episodes  # noqa: E402

p = snakemake.params
eps = make_layout_episodes(p.cell, dict(p.counts), p.seed, image_size=p.image_size, control_hz=p.control_hz,
                           physics_dt=p.physics_dt, min_distance=p.min_distance)
save_episodes(snakemake.output[0], eps)
print(f"{len(eps)} episodes")
