"""Snakemake script for rule `layout_figure`: training layouts and cells, top-down."""

from ectlab.run.job import job

snakemake = job(globals())  # threads, fd-level log capture (ectlab.run.job)

from ectlab.eval.cells import load_episodes  # noqa: E402
from ectlab.layout_study.tables import layout_figure  # noqa: E402

eps = {}
for path in snakemake.input:
    for e in load_episodes(path):
        eps.setdefault(e.cell, []).append(e)
layout_figure(snakemake.output[0], eps)
