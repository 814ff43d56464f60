"""Snakemake script for rule `object_counterparts`: forwards params to
ectlab.data.object_centric."""

from ectlab.run.job import job

snakemake = job(globals())  # threads, fd-level log capture (ectlab.run.job)

from ectlab.data.object_centric import ObjectCentric, build_object_counterparts  # noqa: E402

p = snakemake.params
print(build_object_counterparts(
    demo_path=snakemake.input[0],
    out_path=snakemake.output.demos,
    pairs_path=snakemake.output.pairs,
    summary_path=snakemake.output.summary,
    constructions=[ObjectCentric.from_dict(c) for c in p.constructions],
    image_size=p.image_size,
    control_hz=p.control_hz,
    physics_dt=p.physics_dt,
    seed=p.seed,
    max_sources=p.max_sources,
    step_factor=p.replay_step_factor,
    step_margin=p.replay_step_margin,
))
