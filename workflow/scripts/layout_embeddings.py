"""Snakemake script for rule `layout_embeddings`."""

from ectlab.run.job import job

snakemake = job(globals())  # threads, fd-level log capture (ectlab.run.job)

from ectlab.layout_study.pipeline import layout_embeddings  # noqa: E402

texts = layout_embeddings(list(snakemake.input), snakemake.output[0])
print(f"{len(texts)} instruction texts embedded")
