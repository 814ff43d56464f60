"""Snakemake script for rule `posgen_table`."""

from ectlab.run.job import job

snakemake = job(globals())  # threads, fd-level log capture (ectlab.run.job)

from ectlab.eval.posgen import write_position_curve  # noqa: E402

o = snakemake.output
write_position_curve(list(snakemake.input.records), list(snakemake.input.episodes),
                     {k: list(v) for k, v in dict(snakemake.params.trained_tasks).items()},
                     csv=o.csv, md=o.md, png=o.png, alpha=snakemake.params.alpha)
