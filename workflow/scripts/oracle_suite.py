"""Snakemake script for rule `oracle_suite`."""

from ectlab.run.job import job

snakemake = job(globals())  # threads, fd-level log capture (ectlab.run.job)

import pandas as pd  # noqa: E402

from ectlab.eval.pipeline import oracle_rows  # noqa: E402

df = pd.DataFrame(oracle_rows(list(snakemake.input)))
df.to_csv(snakemake.output[0], index=False)
print(df.groupby("cell").success.mean())
