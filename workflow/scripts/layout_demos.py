"""Snakemake script for rule `layout_demos`: expert demos of one task in one layout."""

import os
import sys

snakemake = globals()["snakemake"]  # injected by Snakemake's `script:` directive
os.environ["OMP_NUM_THREADS"] = str(snakemake.threads)
sys.stdout = sys.stderr = open(snakemake.log[0], "w", buffering=1)

from ectlab.layout_study.demos import generate_layout_demos  # noqa: E402

p = snakemake.params
print(generate_layout_demos(snakemake.output[0], p.task, p.layout, n_demos=p.n_demos, max_attempts=p.max_attempts,
                            seed=p.seed, waypoint_noise=p.waypoint_noise, image_size=p.image_size,
                            control_hz=p.control_hz, physics_dt=p.physics_dt))
