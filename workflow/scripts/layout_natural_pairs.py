"""Snakemake script for rule `layout_natural_pairs`: natural pairs among one selection."""

from ectlab.run.job import job

snakemake = job(globals())  # threads, fd-level log capture (ectlab.run.job)

from ectlab.layout_study.pipeline import write_layout_natural_pairs  # noqa: E402

p = snakemake.params
df = write_layout_natural_pairs(snakemake.input.selections, p.selection, snakemake.output[0], seed=p.seed,
                                min_displacement=p.min_displacement, partners_per_demo=p.partners_per_demo)
print(f"{len(df)} natural pairs over {df['instruction'].nunique()} instructions")
