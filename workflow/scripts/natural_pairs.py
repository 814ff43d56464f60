"""Snakemake script for rule `natural_pairs`: the natural pair index of one scale's pool."""

from ectlab.run.job import job

snakemake = job(globals())  # threads, fd-level log capture (ectlab.run.job)

from ectlab.training.natural_pairs import write_natural_pairs  # noqa: E402

p = snakemake.params
df = write_natural_pairs(list(snakemake.input.demos), snakemake.input.subsets, snakemake.output[0],
                         scale=p.scale, seed=p.seed, min_displacement=p.min_displacement,
                         partners_per_demo=p.partners_per_demo)
anchors = len(df.drop_duplicates(["source_file", "source_demo"]))
print(f"{len(df)} natural pairs, {anchors} anchor demos, {df['instruction'].nunique()} instructions")
