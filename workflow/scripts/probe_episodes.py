"""Snakemake script for rule `probe_episodes`."""

from ectlab.run.job import job

snakemake = job(globals())  # threads, fd-level log capture (ectlab.run.job)

from ectlab.eval.cells import save_episodes  # noqa: E402
from ectlab.eval.probes import make_probe_suite  # noqa: E402

p = snakemake.params
eps = make_probe_suite(p.suite, list(p.tasks), p.n, p.seed, image_size=p.image_size, control_hz=p.control_hz,
                       physics_dt=p.physics_dt)
save_episodes(snakemake.output[0], eps)
print(f"{len(eps)} probe episodes")
