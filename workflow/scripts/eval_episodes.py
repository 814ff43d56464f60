"""Snakemake script for rule `eval_episodes` (and `mech_episodes`)."""

from ectlab.run.job import job

snakemake = job(globals())  # threads, fd-level log capture (ectlab.run.job)

from ectlab.eval.cells import make_suite_cell, save_episodes  # noqa: E402

p = snakemake.params
eps = make_suite_cell(p.suite, p.cell, p.n, p.seed, tasks=list(p.tasks), image_size=p.image_size,
                      control_hz=p.control_hz, physics_dt=p.physics_dt)
save_episodes(snakemake.output[0], eps)
print(f"{len(eps)} episodes")
