"""Snakemake script for the `paper_figure_*` rules: one paper figure (PNG + PDF)."""

from ectlab.run.job import job

snakemake = job(globals())  # threads, fd-level log capture (ectlab.run.job)

from ectlab.report.figures import make_figure  # noqa: E402

inp = snakemake.input
make_figure(snakemake.params.figure, outputs=[snakemake.output.png, snakemake.output.pdf],
            records=list(inp.records), labels=list(inp.labels), demos=list(inp.demos),
            subsets=inp.subsets[0] if len(inp.subsets) else None, **snakemake.params.options)
