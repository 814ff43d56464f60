# Stage 2: ECT data -- counterpart construction with replay filtering (paper App. F).


def counterpart_transforms(suite):
    """The configured transform family of `suite` as plain dicts (tracked as params)."""
    return [
        {"name": t["name"], "mirror": t.get("mirror"), "shift": list(t.get("shift", [0.0, 0.0]))}
        for t in config["counterparts"]["transforms"][suite]
    ]


def counterpart_path(suite, task, kind):
    ext = {"demos": ".hdf5", "pairs": "_pairs.csv", "summary": "_summary.json"}[kind]
    return f"results/counterparts/{suite}/{task}{ext}"


def all_counterpart_paths(kind):
    return [counterpart_path(s, t, kind) for s, t in suite_tasks()]


rule counterparts:
    """Mirror / shift each demo of one task, replay the transformed path, keep successes."""
    input:
        "results/demos/{suite}/{task}.hdf5",
    output:
        demos="results/counterparts/{suite}/{task}.hdf5",
        pairs="results/counterparts/{suite}/{task}_pairs.csv",
        summary="results/counterparts/{suite}/{task}_summary.json",
    log:
        "results/logs/counterparts/{suite}/{task}.log",
    benchmark:
        "results/benchmarks/counterparts/{suite}/{task}.tsv"
    threads: config["resources"]["counterpart_threads"]
    resources:
        mem_mb=2000,
        runtime=120,
    params:
        code=code("counterparts.py"),
        transforms=lambda wc: counterpart_transforms(wc.suite),
        center=list(config["counterparts"]["center"]),
        max_sources=config["counterparts"]["max_sources_per_task"],
        replay_step_factor=config["counterparts"]["replay_step_factor"],
        replay_step_margin=config["counterparts"]["replay_step_margin"],
        **sim_params(),
    script:
        "../scripts/counterparts.py"


rule pair_index:
    """One row per kept five-tuple (l, s, s', a, a'), read by the training samplers."""
    input:
        all_counterpart_paths("pairs"),
    output:
        "results/counterparts/pair_index.csv",
    log:
        "results/logs/pair_index.log",
    params:
        code=code("pair_index.py"),
    script:
        "../scripts/pair_index.py"


rule counterpart_yield:
    """Attempted / kept / yield and the action discrepancy by suite x transform."""
    input:
        all_counterpart_paths("summary"),
    output:
        **outputs("counterpart_yield"),
    log:
        "results/logs/counterpart_yield.log",
    params:
        code=code("counterpart_yield.py"),
    script:
        "../scripts/counterpart_yield.py"


# ---- object-centric counterparts (ectlab.data.object_centric, issue 38): fixtures stay, the
# named object moves; the counterparts of methods ect_obj_data / ect_obj_loss.  Their own
# files and pair index, so adding or changing them never reruns the mirror stage's jobs.

OBJECT_PAIR_INDEX = "results/counterparts_obj/pair_index.csv"


def object_constructions(suite):
    """The configured object-centric constructions of `suite` as plain dicts (tracked as params)."""
    return [dict(c) for c in config["counterparts"]["object_centric"].get(suite, [])]


def object_counterpart_paths(kind):
    ext = {"demos": ".hdf5", "pairs": "_pairs.csv", "summary": "_summary.json"}[kind]
    return [f"results/counterparts_obj/{s}/{t}{ext}" for s, t in suite_tasks() if object_constructions(s)]


rule object_counterparts:
    """Move the named object of each demo of one task (fixtures stay), translate the pick
    segment with it, replay, keep successes."""
    input:
        "results/demos/{suite}/{task}.hdf5",
    output:
        demos="results/counterparts_obj/{suite}/{task}.hdf5",
        pairs="results/counterparts_obj/{suite}/{task}_pairs.csv",
        summary="results/counterparts_obj/{suite}/{task}_summary.json",
    log:
        "results/logs/object_counterparts/{suite}/{task}.log",
    benchmark:
        "results/benchmarks/object_counterparts/{suite}/{task}.tsv"
    threads: config["resources"]["counterpart_threads"]
    resources:
        mem_mb=2000,
        runtime=120,
    params:
        code=code("object_counterparts.py"),
        constructions=lambda wc: object_constructions(wc.suite),
        seed=config["seed"],
        max_sources=config["counterparts"]["max_sources_per_task"],
        replay_step_factor=config["counterparts"]["object_replay_step_factor"],
        replay_step_margin=config["counterparts"]["replay_step_margin"],
        **sim_params(),
    script:
        "../scripts/object_counterparts.py"


rule object_pair_index:
    """One row per kept object-centric five-tuple, read by methods ect_obj_data / ect_obj_loss."""
    input:
        object_counterpart_paths("pairs"),
    output:
        OBJECT_PAIR_INDEX,
    log:
        "results/logs/object_pair_index.log",
    params:
        code=code("pair_index.py"),
    script:
        "../scripts/pair_index.py"


rule object_counterpart_yield:
    """Attempted / kept / yield by suite x object-centric construction."""
    input:
        object_counterpart_paths("summary"),
    output:
        **outputs("object_counterpart_yield"),
    log:
        "results/logs/object_counterpart_yield.log",
    params:
        code=code("counterpart_yield.py"),
    script:
        "../scripts/counterpart_yield.py"


rule object_counterpart_separability:
    """Visual separability of each object-centric construction (as counterpart_separability)."""
    input:
        OBJECT_PAIR_INDEX,
    output:
        **outputs("object_counterpart_separability"),
    log:
        "results/logs/object_counterpart_separability.log",
    params:
        code=code("counterpart_separability.py"),
        alpha=config["stats"]["alpha"],
    script:
        "../scripts/counterpart_separability.py"


rule counterpart_separability:
    """Visual separability of each construction: a pixel classifier's cross-validated recall
    of the branch from the t = 0 agent view, and the between / within pixel-distance ratio."""
    input:
        rules.pair_index.output,
    output:
        **outputs("counterpart_separability"),
    log:
        "results/logs/counterpart_separability.log",
    params:
        code=code("counterpart_separability.py"),
        alpha=config["stats"]["alpha"],
    script:
        "../scripts/counterpart_separability.py"


rule conditional_support_figure:
    """Mean lateral action of originals vs y-mirror counterparts (paper Fig. conditional_support)."""
    input:
        all_counterpart_paths("summary"),
    output:
        **outputs("conditional_support"),
    log:
        "results/logs/conditional_support_figure.log",
    params:
        code=code("conditional_support_figure.py"),
    script:
        "../scripts/conditional_support_figure.py"


rule counterpart_filmstrip:
    """One original beside each of its transforms, first task of every suite."""
    input:
        demos=[demo_path(s, task_ids(s)[0]) for s in SUITES],
        counterparts=[counterpart_path(s, task_ids(s)[0], "demos") for s in SUITES],
    output:
        **outputs("counterpart_filmstrip"),
    log:
        "results/logs/counterpart_filmstrip.log",
    resources:
        mem_mb=2000,
    params:
        code=code("counterpart_filmstrip.py"),
    script:
        "../scripts/counterpart_filmstrip.py"


rule counterparts_all:
    """Target: everything of the counterpart stage."""
    input:
        rules.pair_index.output,
        rules.counterpart_yield.output,
        rules.counterpart_separability.output,
        rules.object_counterpart_yield.output,
        rules.object_counterpart_separability.output,
        rules.conditional_support_figure.output,
        rules.counterpart_filmstrip.output,
