"""Snakemake script for rule `paper_table_swap_coverage`."""

from ectlab.run.job import job

snakemake = job(globals())  # threads, fd-level log capture (ectlab.run.job)

from ectlab.report.swap_coverage import make_swap_coverage  # noqa: E402

inp, out, p = snakemake.input, snakemake.output, snakemake.params
df = make_swap_coverage(outputs={"csv": out.csv, "md": out.md, "tex": out.tex}, episode_files=list(inp.episodes),
                        demo_files=list(inp.demos), counterpart_files=list(inp.counterparts),
                        subsets=inp.subsets, pair_index=inp.pair_index, scale=p.scale, id_quantile=p.id_quantile,
                        episodes_outputs={"csv": out.distances_csv, "md": out.distances_md,
                                          "tex": out.distances_tex},
                        records=list(inp.records))
print(df.to_string(index=False))
