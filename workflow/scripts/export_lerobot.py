"""Snakemake script for rule `export_lerobot`: forwards params to ectlab.export.lerobot."""

from pathlib import Path

from ectlab.run.job import job

snakemake = job(globals())  # threads, fd-level log capture (ectlab.run.job)

from ectlab.export.lerobot import export_lerobot  # noqa: E402

p = snakemake.params
summary = export_lerobot(
    demo_paths=list(snakemake.input.demos),
    out=Path(snakemake.output[0]).parent.parent,   # results/export/lerobot
    counterpart_paths=list(snakemake.input.counterparts),
    pair_index=snakemake.input.pairs,
    fps=p.fps,
    repo_id=p.repo_id,
)
print(summary)
