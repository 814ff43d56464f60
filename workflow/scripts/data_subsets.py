"""Snakemake script for rule `data_subsets` (and `mech_subsets`): nested per-task subsets of the
original demos."""

from ectlab.run.job import job

snakemake = job(globals())  # threads, fd-level log capture (ectlab.run.job)

from ectlab.training.subsets import write_subsets  # noqa: E402

p = snakemake.params
out = write_subsets(list(snakemake.input), snakemake.output[0], p.scales, p.demos_per_task, p.seed,
                    heldout_per_task=p.heldout_per_task)
for scale, per_file in out.items():
    print(scale, sum(len(v) for v in per_file.values()), "demos")
