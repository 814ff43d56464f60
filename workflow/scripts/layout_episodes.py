"""Snakemake script for rule `layout_episodes`: stored episodes of one layout-study cell."""

from ectlab.run.job import job

snakemake = job(globals())  # threads, fd-level log capture (ectlab.run.job)

from ectlab.eval.cells import save_episodes  # noqa: E402
from ectlab.layout_study.cells import make_layout_episodes  # noqa: E402

p = snakemake.params
eps = make_layout_episodes(p.cell, dict(p.counts), p.seed, image_size=p.image_size, control_hz=p.control_hz,
                           physics_dt=p.physics_dt, min_distance=p.min_distance)
save_episodes(snakemake.output[0], eps)
print(f"{len(eps)} episodes")
