# The position-generalization curve (issue 38, item 3; ectlab.eval.posgen): a development
# cell family.  The named object (target `object`) or the place target (`place`) displaced
# by eval.posgen.distances_cm from the episode's id-cell base scene; stored episodes, the
# rollouts of the selected grid models (eval.posgen.models) and the table / figure
# position_curve.  Target `posgen`; part of `all` only with eval.posgen.in_all.

POSGEN = config["eval"]["posgen"]

from ectlab.eval.posgen import applicable_tasks as _posgen_applicable


def posgen_targets(suite):
    """The configured families that apply to at least one configured task of `suite`."""
    return [t for t in POSGEN["targets"] if _posgen_applicable(suite, task_ids(suite), t)]


def posgen_suites():
    return [s for s in SUITES if posgen_targets(s)]


def posgen_episode_paths(suite=None):
    suites = [suite] if suite else posgen_suites()
    return [f"results/episodes/{s}/posgen_{t}.hdf5" for s in suites for t in posgen_targets(s)]


def posgen_jobs():
    """The grid models the curve evaluates (eval.posgen.models)."""
    main = config["stats"]["main_scale"]
    sel = POSGEN["models"]
    return [j for j in training_jobs()
            if sel == "all" or (j[2] == main and (sel == "main" or j[0] == "prefix"))]


def posgen_record_paths():
    return [f"results/posgen/{a}/{m}/s{sc}/seed{sd}/{s}.parquet" for a, m, sc, sd in posgen_jobs()
            for s in posgen_suites()]


rule posgen_episodes:
    """Stored position-generalization episodes of one suite and family: every applicable task,
    every distance (ectlab.eval.posgen)."""
    output:
        "results/episodes/{suite}/posgen_{target}.hdf5",
    wildcard_constraints:
        target="object|place",
    log:
        "results/logs/eval_episodes/{suite}_posgen_{target}.log",
    benchmark:
        "results/benchmarks/eval_episodes/{suite}_posgen_{target}.tsv"
    threads: 1
    resources:
        mem_mb=1500,
        runtime=30,
    params:
        code=code("posgen_episodes.py"),
        suite=lambda wc: wc.suite,
        target=lambda wc: wc.target,
        tasks=lambda wc: task_ids(wc.suite),
        distances=POSGEN["distances_cm"],
        n=POSGEN["episodes_per_task"],
        seed=config["seed"],
        **sim_params(),
    script:
        "../scripts/posgen_episodes.py"


rule posgen_eval:
    """Roll out one trained model on one suite's position-generalization episodes."""
    input:
        policy=f"{MODEL_DIR}/policy.pt",
        episodes=lambda wc: posgen_episode_paths(wc.suite),
        embeddings="results/language/embeddings.npz",
    output:
        "results/posgen/{arch}/{method}/s{scale}/seed{seed}/{suite}.parquet",
    log:
        "results/logs/posgen/{arch}_{method}_s{scale}_seed{seed}_{suite}.log",
    benchmark:
        "results/benchmarks/posgen/{arch}_{method}_s{scale}_seed{seed}_{suite}.tsv"
    threads: EVAL["threads"]
    resources:
        mem_mb=EVAL["mem_mb"],
        runtime=60,
    params:
        code=code("evaluate.py"),
        model_info=lambda wc: {"arch": wc.arch, "method": wc.method, "scale": int(wc.scale), "seed": int(wc.seed)},
        **rollout_params(),
        seed=config["seed"],
    script:
        "../scripts/evaluate.py"


rule posgen_table:
    """Success against displacement per suite, model and family (Wilson intervals, per-seed
    rates, the distance at which success halves) and its figure."""
    input:
        records=posgen_record_paths(),
        episodes=posgen_episode_paths(),
    output:
        **outputs("position_curve"),
        **outputs("position_curve_figure"),
    log:
        "results/logs/posgen_table.log",
    params:
        code=code("posgen_table.py"),
        trained_tasks={s: task_ids(s) for s in SUITES},
        alpha=config["stats"]["alpha"],
    script:
        "../scripts/posgen_table.py"


rule posgen_episodes_all:
    """Target: every position-generalization episode file (for evaluating models outside the grid)."""
    input:
        posgen_episode_paths(),


rule posgen:
    """Target: the position-generalization curve (table and figure)."""
    input:
        rules.posgen_table.output,
