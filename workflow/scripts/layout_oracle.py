"""Snakemake script for rule `layout_oracle`: the oracle on every layout-study episode."""

from ectlab.run.job import job

snakemake = job(globals())  # threads, fd-level log capture (ectlab.run.job)

from ectlab.layout_study.evaluation import oracle_summary  # noqa: E402

print(oracle_summary(list(snakemake.input), snakemake.output[0], snakemake.params.min_rate).to_string(index=False))
