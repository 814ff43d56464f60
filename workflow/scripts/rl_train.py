"""Snakemake script for rule `rl_train`: PPO post-training of one (arch, method, scale, seed) model."""

from ectlab.run.job import job

snakemake = job(globals())  # threads, fd-level log capture (ectlab.run.job)

from ectlab.rl.pipeline import rl_job  # noqa: E402

p = snakemake.params
summary = rl_job(
    start_policy=snakemake.input.policy, embeddings=snakemake.input.embeddings, rl=dict(p.rl),
    tasks=[tuple(t) for t in p.tasks], master_seed=p.seed, image_size=p.image_size, control_hz=p.control_hz,
    physics_dt=p.physics_dt, reserved=p.reserved, work_dir=p.work_dir, outputs=dict(snakemake.output),
    threads=snakemake.threads, model_info=dict(p.model_info),
)
print(summary)
