"""Snakemake script for rule `layout_train`: one layout-study model."""

from ectlab.run.job import job

snakemake = job(globals())  # threads, fd-level log capture (ectlab.run.job)

from ectlab.layout_study.pipeline import train_layout_model  # noqa: E402

p = snakemake.params
print(train_layout_model(
    model=p.model, seed=p.seed, selections=snakemake.input.selections, embeddings=snakemake.input.embeddings,
    pairs=snakemake.input.get("pairs"), image_size=p.image_size, steps=p.steps, batch_size=p.batch_size, lr=p.lr,
    warmup_steps=p.warmup_steps, ema_decay=p.ema_decay, horizon=p.horizon, checkpoint_every=p.checkpoint_every,
    device=p.device, threads=snakemake.threads, recipe=dict(p.recipe), work_dir=p.work_dir,
    outputs=dict(snakemake.output)))
