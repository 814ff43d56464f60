"""Snakemake script for rule `counterparts` (and `layout_counterparts`): forwards params to
ectlab.data.counterparts."""

from ectlab.run.job import job

snakemake = job(globals())  # threads, fd-level log capture (ectlab.run.job)

from ectlab.data.counterparts import build_counterparts  # noqa: E402
from ectlab.data.transforms import Transform  # noqa: E402

p = snakemake.params
print(build_counterparts(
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
))
