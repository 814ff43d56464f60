# Stage 5: the paper's tables and figures from the evaluation records, and the
# Snakemake report (`snakemake --report results/report.html`).  The tables and figures of
# every stage, their rules, inputs, parameters and captions are registered once in
# ectlab.report.registry; the paper rules below are generated from it, and every rule that
# writes a registered file declares it with outputs(name) (common.smk), which puts it in the
# report.  All statistics live in ectlab.report (tables, swap_coverage, figures).

STATS = config["stats"]

from ectlab.report.registry import paper_figures, paper_tables


def stats_params(names):
    """The statistics settings a table or figure takes (tracked as params)."""
    values = {"B": STATS["bootstrap"], "seed": STATS["seed"], "alpha": STATS["alpha"],
              "main_scale": STATS["main_scale"]}
    return {k: values[k] for k in names}


def paper_table_paths():
    """Every file of the stage-5 tables (the generated rules and swap coverage)."""
    names = [a.name for a in paper_tables()] + ["swap_coverage"]
    return [p for n in names for p in ARTIFACTS[n].files.values()]


def paper_figure_paths():
    return [p for a in paper_figures() for p in a.files.values()]


for _a in paper_tables():

    rule:
        name:
            _a.rule
        input:
            records=(all_eval_paths() if "records" in _a.inputs else [])
            + (replay_eval_paths() if "replay" in _a.inputs else []),
            labels=all_label_paths() if "labels" in _a.inputs else [],
        output:
            **outputs(_a.name),
        log:
            f"results/logs/paper/table_{_a.name}.log",
        params:
            code=code("paper_table.py"),
            table=_a.name,
            options=stats_params(_a.params),
        script:
            "../scripts/paper_table.py"


rule paper_table_swap_coverage:
    """Layout distance of every Swap state to the nearest original / ECT training layout (look-alikes
    matched in the best permutation), and per Swap episode beside every model's success on it."""
    input:
        episodes=[episode_path(s, c) for s in SUITES for c in ("swap", "id") if c in EVAL["cells"]],
        records=all_eval_paths() + replay_eval_paths(),
        demos=all_demo_paths,
        counterparts=all_counterpart_paths("demos"),
        pair_index="results/counterparts/pair_index.csv",
        subsets="results/subsets/subsets.json",
    output:
        **outputs("swap_coverage"),
        **outputs("swap_coverage_episodes", prefix="distances_"),
    log:
        "results/logs/paper/table_swap_coverage.log",
    params:
        code=code("paper_table_swap_coverage.py"),
        scale=STATS["main_scale"],
        id_quantile=90.0,
    script:
        "../scripts/paper_table_swap_coverage.py"


for _a in paper_figures():

    rule:
        name:
            _a.rule
        input:
            records=all_eval_paths() if "records" in _a.inputs else [],
            labels=all_label_paths() if "labels" in _a.inputs else [],
            demos=all_demo_paths() if "demos" in _a.inputs else [],
            subsets=["results/subsets/subsets.json"] if "subsets" in _a.inputs else [],
        output:
            **outputs(_a.name),
        log:
            f"results/logs/paper/figure_{_a.name}.log",
        params:
            code=code("paper_figure.py"),
            figure=_a.name,
            options=stats_params(_a.params),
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
    meets constraints.txt (ectlab.run.provenance); reruns when the environment changes."""
    output:
        "results/tables/provenance.json",
    log:
        "results/logs/provenance.log",
    params:
        code=code("provenance.py"),
        environment=_environment_sha256(),
    script:
        "../scripts/provenance.py"
