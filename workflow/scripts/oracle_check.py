"""Snakemake script for rule `oracle_check`: the oracle table and the broken-cell gate (a
failing cell raises BrokenCellError, whose message ectlab.run.job prints to the terminal)."""

from ectlab.run.job import job

snakemake = job(globals())  # threads, fd-level log capture (ectlab.run.job)

import pandas as pd  # noqa: E402

from ectlab.eval.pipeline import check_oracle, oracle_table  # noqa: E402
from ectlab.report.table_writers import write_frame  # noqa: E402

rows = pd.concat([pd.read_csv(p) for p in snakemake.input], ignore_index=True)
check_oracle(write_frame(oracle_table(rows.to_dict("records")), **snakemake.output), snakemake.params.min_rate)
