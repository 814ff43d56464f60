"""Snakemake script for rule `train`: one (arch, method, scale, seed) policy."""

from ectlab.run.job import job

snakemake = job(globals())  # threads, fd-level log capture (ectlab.run.job)

from ectlab.training.pipeline import train_grid_job  # noqa: E402

p = snakemake.params
summary = train_grid_job(
    arch=p.arch, method=p.method, scale=p.scale, seed=p.seed,
    demo_files=list(snakemake.input.demos), subsets=snakemake.input.subsets,
    embeddings=snakemake.input.embeddings, pair_index=snakemake.input.pairs,
    natural_pairs=snakemake.input.get("natural"), object_pairs=snakemake.input.get("object_pairs"),
    image_size=p.image_size, steps=p.steps, batch_size=p.batch_size, lr=p.lr,
    warmup_steps=p.warmup_steps, ema_decay=p.ema_decay, horizon=p.horizon,
    checkpoint_every=p.checkpoint_every, device=p.device, threads=snakemake.threads,
    validate_every=p.validate_every, recipe=dict(p.recipe),
    work_dir=p.work_dir, outputs=dict(snakemake.output),
)
print(summary)
