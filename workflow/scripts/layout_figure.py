"""Snakemake script for rule `layout_figure`: training layouts and cells, top-down."""

import sys

snakemake = globals()["snakemake"]  # injected by Snakemake's `script:` directive
sys.stdout = sys.stderr = open(snakemake.log[0], "w", buffering=1)

from ectlab.eval.cells import load_episodes  # noqa: E402
from ectlab.layout_study.tables import layout_figure  # noqa: E402

eps = {}
for path in snakemake.input:
    for e in load_episodes(path):
        eps.setdefault(e.cell, []).append(e)
layout_figure(snakemake.output[0], eps)
