"""Snakemake script for rule `demos`: forwards params to ectlab.demos.generate_demos.

Torch-free: nothing here (nor in ectlab.demos) needs to import torch.
"""

import os
import sys

snakemake = globals()["snakemake"]  # injected by Snakemake's `script:` directive

# Cap native thread pools at the job's thread count before numpy/mujoco load.
for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[var] = str(snakemake.threads)

# Send everything -- including output of C libraries -- to the job log.
log = open(snakemake.log[0], "w", buffering=1)
os.dup2(log.fileno(), 1)
os.dup2(log.fileno(), 2)
sys.stdout = sys.stderr = log

from ectlab.demos import generate_demos  # noqa: E402

p = snakemake.params
stats = generate_demos(
    out_path=snakemake.output[0],
    suite=p.suite,
    task=p.task,
    n_demos=p.n_per_task,
    max_attempts=p.max_attempts,
    seed=p.seed,
    layout_noise=p.layout_noise,
    waypoint_noise=p.waypoint_noise,
    image_size=p.image_size,
    control_hz=p.control_hz,
    physics_dt=p.physics_dt,
    action_noise=p.action_noise,
)
print(stats)
