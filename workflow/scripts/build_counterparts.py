"""Snakemake script for rule `counterparts`: forwards params to ectlab.counterparts."""

import os
import sys

snakemake = globals()["snakemake"]  # injected by Snakemake's `script:` directive
for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[var] = str(snakemake.threads)
log = open(snakemake.log[0], "w", buffering=1)
os.dup2(log.fileno(), 1)
os.dup2(log.fileno(), 2)
sys.stdout = sys.stderr = log

from ectlab.counterparts import build_counterparts  # noqa: E402
from ectlab.transforms import Transform  # noqa: E402

p = snakemake.params
stats = build_counterparts(
    demo_path=snakemake.input[0],
    out_path=snakemake.output.demos,
    pairs_path=snakemake.output.pairs,
    summary_path=snakemake.output.summary,
    transforms=[Transform.from_dict(t, center=p.center) for t in p.transforms],
    image_size=p.image_size,
    control_hz=p.control_hz,
    physics_dt=p.physics_dt,
    max_sources=p.max_sources,
    step_factor=p.replay_step_factor,
    step_margin=p.replay_step_margin,
)
print(stats)
