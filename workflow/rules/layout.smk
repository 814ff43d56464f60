# The fixed-budget layout study (the paper's UR5e analog, Sec. 5.3 / App. H.1) and the
# CALVIN analog on its multi-layout data (ectlab.layout_study).  Target: layout_study
# (part of `all` unless layout_study.in_all is false).  Everything lives under results/layout_study/ plus the registered
# table `layout_study` and figure `layout_study_figure` (ectlab.report.registry).

from ectlab.layout_study.budgets import MODELS as LAYOUT_MODELS
from ectlab.layout_study.budgets import demos_needed as _layout_demos_needed
from ectlab.layout_study.budgets import model_names as _layout_model_names
from ectlab.layout_study.cells import LAYOUT_CELLS
from ectlab.layout_study.family import LAYOUT_NAMES, TASKS as LAYOUT_TASKS

LS = config["layout_study"]
LS_ROOT = "results/layout_study"


def layout_demo_path(task, layout):
    return f"{LS_ROOT}/demos/{task}/{layout}.hdf5"


def layout_demo_files():
    return [layout_demo_path(t, l) for t in LAYOUT_TASKS for l in LAYOUT_NAMES]


def layout_models():
    """(model, seed) of every job: the table's models, companions / CALVIN rows if configured."""
    return [(m, s) for m in _layout_model_names(LS["companions"], LS["calvin"]) for s in LS["seeds"]]


def layout_model_dir(model, seed):
    return f"{LS_ROOT}/models/{model}/seed{seed}"


def layout_episode_path(cell):
    return f"{LS_ROOT}/episodes/{cell}.hdf5"


def layout_pairs_input(wc):
    """The pair index a model trains with: natural pairs of its selection, or the constructed one."""
    spec = LAYOUT_MODELS[wc.model]
    if spec.pairs == "natural":
        return {"pairs": f"{LS_ROOT}/pairs/natural_{spec.selection}.csv"}
    if spec.pairs == "constructed":
        return {"pairs": f"{LS_ROOT}/pairs/constructed.csv"}
    return {}


wildcard_constraints:
    ltask="|".join(LAYOUT_TASKS),
    layout="|".join(LAYOUT_NAMES),
    lcell="|".join(LAYOUT_CELLS),
    model="|".join(LAYOUT_MODELS),


rule layout_demos:
    """Expert demonstrations of one task in one layout (demonstrated there, not constructed)."""
    output:
        f"{LS_ROOT}/demos/{{ltask}}/{{layout}}.hdf5",
    log:
        f"results/logs/layout_study/demos/{{ltask}}_{{layout}}.log",
    benchmark:
        f"results/benchmarks/layout_study/demos/{{ltask}}_{{layout}}.tsv"
    threads: config["resources"]["demo_threads"]
    resources:
        mem_mb=2000,
        runtime=60,
    params:
        code=code("layout_demos.py"),
        task=lambda wc: wc.ltask,
        layout=lambda wc: wc.layout,
        n_demos=lambda wc: _layout_demos_needed(LS["budget"])[wc.layout],
        max_attempts=lambda wc: LS["max_attempts_factor"] * _layout_demos_needed(LS["budget"])[wc.layout],
        seed=lambda wc: derive_seed(config["seed"], "layout-demos", wc.ltask, wc.layout),
        waypoint_noise=LS["waypoint_noise"],
        **sim_params(),
    script:
        "../scripts/layout_demos.py"


rule layout_selections:
    """The fixed-budget selections (Standard, quarter, multi-layout, companion) of every model."""
    input:
        layout_demo_files(),
    output:
        f"{LS_ROOT}/selections.json",
    log:
        "results/logs/layout_study/selections.log",
    params:
        code=code("layout_selections.py"),
        tasks=list(LAYOUT_TASKS),
        layouts=list(LAYOUT_NAMES),
        budget=LS["budget"],
        seed=config["seed"],
    script:
        "../scripts/layout_selections.py"


rule layout_natural_pairs:
    """Natural pairs (same object, another layout) among one selection: ECT data + ECT loss."""
    input:
        demos=layout_demo_files(),
        selections=f"{LS_ROOT}/selections.json",
    output:
        f"{LS_ROOT}/pairs/natural_{{selection}}.csv",
    log:
        f"results/logs/layout_study/natural_{{selection}}.log",
    wildcard_constraints:
        selection="multi|multi_companion",
    params:
        code=code("layout_natural_pairs.py"),
        selection=lambda wc: wc.selection,
        seed=config["seed"],
        min_displacement=config["training"]["natural_pairs"]["min_displacement"],
        partners_per_demo=config["training"]["natural_pairs"]["partners_per_demo"],
    script:
        "../scripts/layout_natural_pairs.py"


rule layout_counterparts:
    """CALVIN analog: constructed counterparts (mirror, replay, filter) of one task x layout file."""
    input:
        layout_demo_path("{ltask}", "{layout}"),
    output:
        demos=f"{LS_ROOT}/counterparts/{{ltask}}/{{layout}}.hdf5",
        pairs=f"{LS_ROOT}/counterparts/{{ltask}}/{{layout}}_pairs.csv",
        summary=f"{LS_ROOT}/counterparts/{{ltask}}/{{layout}}_summary.json",
    log:
        f"results/logs/layout_study/counterparts/{{ltask}}_{{layout}}.log",
    benchmark:
        f"results/benchmarks/layout_study/counterparts/{{ltask}}_{{layout}}.tsv"
    threads: config["resources"]["counterpart_threads"]
    resources:
        mem_mb=2000,
        runtime=120,
    params:
        code=code("counterparts.py"),
        transforms=[{"name": t["name"], "mirror": t.get("mirror"), "shift": list(t.get("shift", [0.0, 0.0]))}
                    for t in LS["transforms"]],
        center=list(config["counterparts"]["center"]),
        max_sources=None,
        replay_step_factor=config["counterparts"]["replay_step_factor"],
        replay_step_margin=config["counterparts"]["replay_step_margin"],
        **sim_params(),
    script:
        "../scripts/counterparts.py"


rule layout_constructed_pairs:
    """The constructed pair index of the CALVIN analog (training keeps rows of selected sources)."""
    input:
        [f"{LS_ROOT}/counterparts/{t}/{l}_pairs.csv" for t in LAYOUT_TASKS for l in LAYOUT_NAMES],
    output:
        f"{LS_ROOT}/pairs/constructed.csv",
    log:
        "results/logs/layout_study/constructed_pairs.log",
    params:
        code=code("pair_index.py"),
    script:
        "../scripts/pair_index.py"


rule layout_episodes:
    """Stored episodes of one layout-study cell (App. H.1)."""
    output:
        f"{LS_ROOT}/episodes/{{lcell}}.hdf5",
    log:
        f"results/logs/layout_study/episodes_{{lcell}}.log",
    threads: 1
    resources:
        mem_mb=1500,
        runtime=30,
    params:
        code=code("layout_episodes.py"),
        cell=lambda wc: wc.lcell,
        counts=dict(LS["episodes"]),
        seed=config["seed"],
        min_distance=LS["unseen_min_distance"],
        **sim_params(),
    script:
        "../scripts/layout_episodes.py"


rule layout_oracle:
    """The scripted oracle on every stored layout-study episode; fails below oracle_min_rate."""
    input:
        [layout_episode_path(c) for c in LAYOUT_CELLS],
    output:
        f"{LS_ROOT}/oracle.csv",
    log:
        "results/logs/layout_study/oracle.log",
    threads: 1
    params:
        code=code("layout_oracle.py"),
        min_rate=LS["oracle_min_rate"],
    script:
        "../scripts/layout_oracle.py"


rule layout_embeddings:
    """The frozen-MiniLM embeddings of the study's training and delivered instructions."""
    input:
        [layout_episode_path(c) for c in LAYOUT_CELLS],
    output:
        f"{LS_ROOT}/embeddings.npz",
    log:
        "results/logs/layout_study/embeddings.log",
    threads: 1
    resources:
        mem_mb=2000,
    params:
        code=code("layout_embeddings.py"),
    script:
        "../scripts/layout_embeddings.py"


rule layout_train:
    """Train one layout-study model (compute-matched: the same updates for every model)."""
    input:
        unpack(layout_pairs_input),
        demos=layout_demo_files(),
        selections=f"{LS_ROOT}/selections.json",
        embeddings=f"{LS_ROOT}/embeddings.npz",
        counterparts=lambda wc: ([f"{LS_ROOT}/counterparts/{t}/{l}.hdf5" for t in LAYOUT_TASKS for l in LAYOUT_NAMES]
                                 if LAYOUT_MODELS[wc.model].pairs == "constructed" else []),
    output:
        policy=f"{layout_model_dir('{model}', '{seed}')}/policy.pt",
        log_csv=f"{layout_model_dir('{model}', '{seed}')}/log.csv",
        config=f"{layout_model_dir('{model}', '{seed}')}/config.json",
    log:
        "results/logs/layout_study/train/{model}_seed{seed}.log",
    benchmark:
        "results/benchmarks/layout_study/train/{model}_seed{seed}.tsv"
    threads: config["training"]["threads"]
    priority: 10  # after the main grid's training, before any short job (docs/performance.md: Scheduling)
    resources:
        mem_mb=config["training"]["mem_mb"],
        runtime=config["training"]["runtime"],
        gpu=config["training"]["gpus"],
    params:
        code=code("layout_train.py"),
        model=lambda wc: wc.model,
        seed=lambda wc: int(wc.seed),
        **train_params(without=("validate_every",), steps=LS["steps"], batch_size=LS["batch_size"]),
        work_dir=lambda wc: f"results/work/layout_study/{wc.model}_seed{wc.seed}",
    script:
        "../scripts/layout_train.py"


rule layout_evaluate:
    """Roll out one layout-study model on its cells' stored episodes."""
    input:
        policy=f"{layout_model_dir('{model}', '{seed}')}/policy.pt",
        episodes=lambda wc: [layout_episode_path(c) for c in LAYOUT_MODELS[wc.model].cells],
        embeddings=f"{LS_ROOT}/embeddings.npz",
    output:
        f"{LS_ROOT}/eval/{{model}}/seed{{seed}}.parquet",
    log:
        "results/logs/layout_study/eval/{model}_seed{seed}.log",
    benchmark:
        "results/benchmarks/layout_study/eval/{model}_seed{seed}.tsv"
    threads: EVAL["threads"]
    resources:
        mem_mb=EVAL["mem_mb"],
        runtime=120,
    params:
        code=code("layout_evaluate.py"),
        model=lambda wc: wc.model,
        seed=lambda wc: int(wc.seed),
        **rollout_params(horizon=LS["horizon"]),
        eval_seed=config["seed"],
    script:
        "../scripts/layout_evaluate.py"


rule layout_table:
    """Table beyond_libero's top block (UR5e analog) and the CALVIN analog, Wilson intervals."""
    input:
        oracle=f"{LS_ROOT}/oracle.csv",
        records=[f"{LS_ROOT}/eval/{m}/seed{s}.parquet" for m, s in layout_models()],
        policies=[f"{layout_model_dir(m, s)}/policy.pt" for m, s in layout_models()],
    output:
        **outputs("layout_study"),
    log:
        "results/logs/layout_study/table.log",
    params:
        code=code("layout_table.py"),
        alpha=config["stats"]["alpha"],
    script:
        "../scripts/layout_table.py"


rule layout_figure:
    """The four training layouts and one episode of every cell (top-down schematic)."""
    input:
        [layout_episode_path(c) for c in LAYOUT_CELLS],
    output:
        **outputs("layout_study_figure"),
    log:
        "results/logs/layout_study/figure.log",
    params:
        code=code("layout_figure.py"),
    script:
        "../scripts/layout_figure.py"


def layout_probe_policies():
    """Policies the layout probe reads: every model but the companions (which lack a layout)."""
    return [f"{layout_model_dir(m, s)}/policy.pt" for m, s in layout_models() if not LAYOUT_MODELS[m].companion]


rule layout_probe_table:
    """Offline layout probe: do the models' decodes follow their own layout, and a swapped view?"""
    input:
        policies=layout_probe_policies(),
        demos=layout_demo_files(),
        selections=f"{LS_ROOT}/selections.json",
        embeddings=f"{LS_ROOT}/embeddings.npz",
    output:
        **outputs("layout_probe"),
    log:
        "results/logs/layout_study/probe_table.log",
    threads: 1
    resources:
        mem_mb=3000,
    params:
        code=code("layout_probe_table.py"),
        selection="multi",
        times=[0, 16, 40],
        seed=config["seed"],
    script:
        "../scripts/layout_probe_table.py"


rule layout_study:
    """Target: the fixed-budget layout study and the CALVIN analog (tables, figure, oracle check)."""
    input:
        rules.layout_table.output,
        rules.layout_probe_table.output,
        rules.layout_figure.output,
        f"{LS_ROOT}/oracle.csv",
