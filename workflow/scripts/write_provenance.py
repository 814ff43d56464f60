"""Snakemake script for rule `provenance`."""

import json
import os
import sys

snakemake = globals()["snakemake"]  # injected by Snakemake's `script:` directive
log = open(snakemake.log[0], "w", buffering=1)
os.dup2(log.fileno(), 1)
os.dup2(log.fileno(), 2)
sys.stdout = sys.stderr = log

from ectlab.provenance import provenance, repo_constraints  # noqa: E402

with open(snakemake.output[0], "w", encoding="utf-8") as fh:
    fh.write(json.dumps(provenance(repo_constraints()), indent=1, sort_keys=True) + "\n")
