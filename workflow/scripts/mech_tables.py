"""Snakemake script for rules `mech_readout_table`, `mech_patching_table`,
`mech_injection_table` and `mech_readout_figure` (``params.what`` says which)."""

from ectlab.run.job import job

snakemake = job(globals())  # threads, fd-level log capture (ectlab.run.job)

from ectlab.mech import pipeline as mp  # noqa: E402

p, o = snakemake.params, snakemake.output
files = list(snakemake.input)
if p.what == "readout":
    df = mp.readout_table_from(files, p.alpha)
    mp.write_table(df, o.csv, o.md, o.tex, "tab:mech_readout")
elif p.what == "patching":
    df, spec = mp.patching_tables_from(files, p.B, p.seed, p.alpha)
    mp.write_table(df, o.csv, o.md, o.tex, "tab:mech_patching")
    mp.write_table(spec, o.spec_csv, o.spec_md, o.spec_tex, "tab:mech_specificity")
    print(spec.to_string(index=False))
elif p.what == "injection":
    df = mp.injection_table_from(files)
    mp.write_table(df, o.csv, o.md, o.tex, "tab:mech_injection")
elif p.what == "figure":
    mp.readout_figure_from(files, [o.png, o.pdf])
    df = None
else:
    raise ValueError(f"unknown mech table {p.what!r}")
if df is not None:
    print(df.to_string(index=False))
