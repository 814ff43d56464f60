"""Snakemake script for rule `embed_instructions` (and `embed_probe_instructions`, `mech_embeddings`)."""

from ectlab.run.job import job

snakemake = job(globals())  # threads, fd-level log capture (ectlab.run.job)

from ectlab.language.texts import all_instructions  # noqa: E402
from ectlab.language.embeddings import save_embeddings  # noqa: E402

p = snakemake.params
texts = all_instructions(p.suites, p.tasks_per_suite, list(snakemake.input))
save_embeddings(snakemake.output[0], texts)
print(f"{len(texts)} instruction texts embedded")
