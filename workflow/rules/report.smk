# Stage 5: the paper's tables and figures from the evaluation records, and the
# Snakemake report (`snakemake --report results/report.html`).  All statistics live in
# ectlab.paper_tables / ectlab.paper_figures; the scripts only forward arguments.

STATS = config["stats"]

#: table -> (inputs it reads, statistics parameters it takes)
PAPER_TABLES = {
    "five_cell": (("records", "replay"), ("alpha",)),
    "counterfactual_main": (("records", "replay"), ("main_scale", "alpha")),
    "decomposition": (("records",), ("B", "seed", "alpha", "main_scale")),
    "per_seed": (("records",), ("main_scale",)),
    "key_deltas": (("records",), ("B", "seed", "alpha", "main_scale")),
    "sweep": (("records",), ("alpha",)),
    "cross_arch": (("records",), ("main_scale", "alpha")),
    "label_shares": (("labels",), ("alpha",)),
    "source_completion": (("records", "labels"), ("alpha",)),
}
#: figure -> (inputs it reads, parameters it takes)
PAPER_FIGURES = {
    "cell_success": (("records",), ("alpha",)),
    "ect_gains": (("records",), ("main_scale", "alpha")),
    "trajectory_envelope": (("records", "labels", "demos", "subsets"), ("main_scale",)),
    "label_composition": (("labels",), ("alpha",)),
}
TABLE_EXTS = ("csv", "md", "tex")
FIGURE_EXTS = ("png", "pdf")


def stats_params(names):
    """The statistics settings a table or figure takes (tracked as params)."""
    values = {"B": STATS["bootstrap"], "seed": STATS["seed"], "alpha": STATS["alpha"],
              "main_scale": STATS["main_scale"]}
    return {k: values[k] for k in names}


def paper_table_paths():
    names = list(PAPER_TABLES) + ["swap_coverage"]
    return [f"results/tables/{n}.{e}" for n in names for e in TABLE_EXTS]


def paper_figure_paths():
    return [f"results/figures/{n}.{e}" for n in PAPER_FIGURES for e in FIGURE_EXTS]


for _table, (_needs, _stats) in PAPER_TABLES.items():

    rule:
        name:
            f"paper_table_{_table}"
        input:
            records=(all_eval_paths() if "records" in _needs else [])
            + (replay_eval_paths() if "replay" in _needs else []),
            labels=all_label_paths() if "labels" in _needs else [],
        output:
            csv=report(
                f"results/tables/{_table}.csv",
                caption=f"../report/{_table}.rst",
                category="Tables",
                labels={"table": _table},
            ),
            md=f"results/tables/{_table}.md",
            tex=f"results/tables/{_table}.tex",
        log:
            f"results/logs/paper/table_{_table}.log",
        params:
            code=code("paper_table.py"),
            table=_table,
            options=stats_params(_stats),
        script:
            "../scripts/paper_table.py"


rule paper_table_swap_coverage:
    """Layout distance of every Swap state to the nearest original / ECT training layout."""
    input:
        episodes=[episode_path(s, c) for s in SUITES for c in ("swap", "id") if c in EVAL["cells"]],
        demos=all_demo_paths,
        counterparts=all_counterpart_paths("demos"),
        pair_index="results/counterparts/pair_index.csv",
        subsets="results/subsets/subsets.json",
    output:
        csv=report(
            "results/tables/swap_coverage.csv",
            caption="../report/swap_coverage.rst",
            category="Tables",
            labels={"table": "swap_coverage"},
        ),
        md="results/tables/swap_coverage.md",
        tex="results/tables/swap_coverage.tex",
        distances="results/tables/swap_coverage_episodes.csv",
    log:
        "results/logs/paper/table_swap_coverage.log",
    params:
        code=code("paper_swap_coverage.py"),
        scale=STATS["main_scale"],
        id_quantile=90.0,
    script:
        "../scripts/paper_swap_coverage.py"


for _figure, (_needs, _stats) in PAPER_FIGURES.items():

    rule:
        name:
            f"paper_figure_{_figure}"
        input:
            records=all_eval_paths() if "records" in _needs else [],
            labels=all_label_paths() if "labels" in _needs else [],
            demos=all_demo_paths() if "demos" in _needs else [],
            subsets=["results/subsets/subsets.json"] if "subsets" in _needs else [],
        output:
            png=report(
                f"results/figures/{_figure}.png",
                caption=f"../report/{_figure}.rst",
                category="Figures",
                labels={"figure": _figure},
            ),
            pdf=f"results/figures/{_figure}.pdf",
        log:
            f"results/logs/paper/figure_{_figure}.log",
        params:
            code=code("paper_figure.py"),
            figure=_figure,
            options=stats_params(_stats),
        resources:
            mem_mb=2000,
        script:
            "../scripts/paper_figure.py"


rule tables_all:
    """Target: every paper table (CSV, Markdown, LaTeX)."""
    input:
        paper_table_paths(),


rule figures_all:
    """Target: every paper figure (PNG, PDF)."""
    input:
        paper_figure_paths(),


rule provenance:
    """The lock the tables were made with: the installed environment's hash and whether it
    meets constraints.txt (ectlab.provenance); reruns when the environment changes."""
    output:
        "results/tables/provenance.json",
    log:
        "results/logs/provenance.log",
    params:
        code=code("write_provenance.py"),
        environment=_environment_sha256(),
    script:
        "../scripts/write_provenance.py"
