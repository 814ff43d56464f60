"""Snakemake script for rule `provenance`."""

from ectlab.run.job import job

snakemake = job(globals())  # threads, fd-level log capture (ectlab.run.job)

import json  # noqa: E402

from ectlab.run.provenance import provenance, repo_constraints  # noqa: E402

with open(snakemake.output[0], "w", encoding="utf-8") as fh:
    fh.write(json.dumps(provenance(repo_constraints()), indent=1, sort_keys=True) + "\n")
