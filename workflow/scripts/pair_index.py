"""Snakemake script for rule `pair_index` (and `layout_constructed_pairs`): concatenate the
per-task pair indices."""

from ectlab.run.job import job

snakemake = job(globals())  # threads, fd-level log capture (ectlab.run.job)

from ectlab.data.counterparts import merge_pair_indices  # noqa: E402

df = merge_pair_indices(list(snakemake.input))
df.to_csv(snakemake.output[0], index=False)
print(f"{len(df)} pairs")
