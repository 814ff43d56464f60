"""Snakemake script for rule `demos`: forwards params to ectlab.data.demos.generate_demos.

Torch-free: nothing here (nor in ectlab.data.demos) needs to import torch.
"""

from ectlab.run.job import job

snakemake = job(globals())  # threads, fd-level log capture (ectlab.run.job)

from ectlab.data.demos import generate_demos  # noqa: E402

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
