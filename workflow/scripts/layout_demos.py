"""Snakemake script for rule `layout_demos`: expert demos of one task in one layout."""

from ectlab.run.job import job

snakemake = job(globals())  # threads, fd-level log capture (ectlab.run.job)

from ectlab.layout_study.demos import generate_layout_demos  # noqa: E402

p = snakemake.params
print(generate_layout_demos(snakemake.output[0], p.task, p.layout, n_demos=p.n_demos, max_attempts=p.max_attempts,
                            seed=p.seed, waypoint_noise=p.waypoint_noise, image_size=p.image_size,
                            control_hz=p.control_hz, physics_dt=p.physics_dt))
