"""Snakemake script for rule `probe_episodes`."""

import os
import sys

snakemake = globals()["snakemake"]  # injected by Snakemake's `script:` directive
os.environ["OMP_NUM_THREADS"] = str(snakemake.threads)
sys.stdout = sys.stderr = open(snakemake.log[0], "w", buffering=1)

from ectlab.eval.cells import save_episodes  # noqa: E402
from ectlab.eval.probes import make_probe_suite  # noqa: E402

p = snakemake.params
eps = make_probe_suite(p.suite, list(p.tasks), p.n, p.seed, image_size=p.image_size, control_hz=p.control_hz,
                       physics_dt=p.physics_dt)
save_episodes(snakemake.output[0], eps)
print(f"{len(eps)} probe episodes")
