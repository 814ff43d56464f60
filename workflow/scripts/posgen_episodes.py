"""Snakemake script for rule `posgen_episodes`."""

from ectlab.run.job import job

snakemake = job(globals())  # threads, fd-level log capture (ectlab.run.job)

from ectlab.eval.cells import save_episodes  # noqa: E402
from ectlab.eval.posgen import make_posgen_suite  # noqa: E402

p = snakemake.params
eps = make_posgen_suite(p.suite, p.target, list(p.tasks), list(p.distances), p.n, p.seed, image_size=p.image_size,
                        control_hz=p.control_hz, physics_dt=p.physics_dt)
save_episodes(snakemake.output[0], eps)
print(f"{len(eps)} position-generalization episodes ({p.target})")
