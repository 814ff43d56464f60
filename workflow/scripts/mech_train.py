"""Snakemake script for rule `mech_train`: one diagnosis model (Standard, 100% data, every
task of the diagnosis suite; no counterparts, so no pair index)."""

from ectlab.run.job import job

snakemake = job(globals())  # threads, fd-level log capture (ectlab.run.job)

from ectlab.training.pipeline import train_grid_job  # noqa: E402

p = snakemake.params
summary = train_grid_job(
    arch=p.arch, method="standard", scale=100, seed=p.seed,
    demo_files=list(snakemake.input.demos), subsets=snakemake.input.subsets,
    embeddings=snakemake.input.embeddings, pair_index=None,
    image_size=p.image_size, steps=p.steps, batch_size=p.batch_size, lr=p.lr,
    warmup_steps=p.warmup_steps, ema_decay=p.ema_decay, horizon=p.horizon,
    checkpoint_every=p.checkpoint_every, device=p.device, threads=snakemake.threads,
    validate_every=p.validate_every, recipe=dict(p.recipe),
    work_dir=p.work_dir, outputs=dict(snakemake.output),
)
print(summary)
