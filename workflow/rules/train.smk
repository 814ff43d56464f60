# Stage 3: the frozen-LM embeddings, nested data-scale subsets and policy training
# (Standard / ECT data / ECT data + ECT loss; original data + ECT loss over natural pairs
# when a grid entry asks for it) across seeds and scales.


def training_jobs():
    """(arch, method, scale, seed) for every job of the configured grid, in order."""
    return [
        (g["arch"], g["method"], g["scale"], s)
        for g in config["training"]["grid"]
        for s in g["seeds"]
    ]


def all_model_paths():
    return [f"{model_dir(*j)}/policy.pt" for j in training_jobs()]


rule embed_instructions:
    """Every instruction text any stage delivers, embedded once by the frozen MiniLM."""
    input:
        lambda wc: all_episode_paths(),
    output:
        "results/language/embeddings.npz",
    log:
        "results/logs/embed_instructions.log",
    benchmark:
        "results/benchmarks/embed_instructions.tsv"
    threads: 1
    resources:
        mem_mb=2000,
        runtime=10,
    params:
        code=code("embed_instructions.py"),
        suites=SUITES,
        tasks_per_suite={s: n_tasks(config, s) for s in SUITES},
    script:
        "../scripts/embed_instructions.py"


rule embed_probe_instructions:
    """The targeted probes' instruction texts, embedded apart from the main table so that
    adding or changing probes never retrains a model."""
    input:
        lambda wc: [f"results/episodes/{s}/probe.hdf5" for s in SUITES],
    output:
        "results/language/probe_embeddings.npz",
    log:
        "results/logs/embed_probe_instructions.log",
    threads: 1
    resources:
        mem_mb=2000,
        runtime=10,
    params:
        code=code("embed_instructions.py"),
        suites=SUITES,
        tasks_per_suite={s: n_tasks(config, s) for s in SUITES},
    script:
        "../scripts/embed_instructions.py"


rule data_subsets:
    """Nested, seeded per-task subsets of the original demos (25% in 50% in 100%)."""
    input:
        all_demo_paths,
    output:
        "results/subsets/subsets.json",
    log:
        "results/logs/data_subsets.log",
    params:
        code=code("data_subsets.py"),
        demos_per_task=config["training"]["demos_per_task"],
        heldout_per_task=config["training"]["heldout_per_task"],
        scales=sorted({g["scale"] for g in config["training"]["grid"]} | {100}),
        seed=config["seed"],
    script:
        "../scripts/data_subsets.py"


def natural_pairs_path(scale):
    return f"results/pairs/natural_pairs_s{scale}.csv"


def natural_pairs_input(wc):
    """The natural pair index, for method original_ect_loss only (other jobs never build it)."""
    return {"natural": natural_pairs_path(wc.scale)} if wc.method == "original_ect_loss" else {}


def object_pairs_input(wc):
    """The object-centric pair index, for methods ect_obj_data / ect_obj_loss only."""
    return {"object_pairs": OBJECT_PAIR_INDEX} if wc.method in ("ect_obj_data", "ect_obj_loss") else {}


rule natural_pairs:
    """Natural pairs among one scale's training pool (ectlab.training.natural_pairs): same
    instruction, different layout, a seeded partner per demo, aligned by a linear time warp;
    the pairs of method original_ect_loss ("original data + ECT loss")."""
    input:
        demos=all_demo_paths,
        subsets="results/subsets/subsets.json",
    output:
        "results/pairs/natural_pairs_s{scale}.csv",
    log:
        "results/logs/natural_pairs_s{scale}.log",
    params:
        code=code("natural_pairs.py"),
        scale=lambda wc: int(wc.scale),
        seed=config["seed"],
        min_displacement=config["training"]["natural_pairs"]["min_displacement"],
        partners_per_demo=config["training"]["natural_pairs"]["partners_per_demo"],
    script:
        "../scripts/natural_pairs.py"


rule train:
    """Train one policy: (arch, method, data scale, seed)."""
    input:
        unpack(natural_pairs_input),
        unpack(object_pairs_input),
        demos=all_demo_paths,
        subsets="results/subsets/subsets.json",
        embeddings="results/language/embeddings.npz",
        pairs="results/counterparts/pair_index.csv",
    output:
        policy=f"{MODEL_DIR}/policy.pt",
        log_csv=f"{MODEL_DIR}/log.csv",
        config=f"{MODEL_DIR}/config.json",
        versions=f"{MODEL_DIR}/versions.json",
        validation=f"{MODEL_DIR}/validation.json",
    log:
        "results/logs/train/{arch}_{method}_s{scale}_seed{seed}.log",
    benchmark:
        "results/benchmarks/train/{arch}_{method}_s{scale}_seed{seed}.tsv"
    threads: config["training"]["threads"]
    priority: 20  # main-grid training first: the longest jobs, and the most rollouts wait on them (docs/performance.md: Scheduling)
    resources:
        mem_mb=config["training"]["mem_mb"],
        runtime=config["training"]["runtime"],
        gpu=config["training"]["gpus"],
    params:
        code=code("train.py"),
        arch=lambda wc: wc.arch,
        method=lambda wc: wc.method,
        scale=lambda wc: int(wc.scale),
        seed=lambda wc: int(wc.seed),
        **train_params(),
        work_dir=lambda wc: f"results/work/train/{wc.arch}_{wc.method}_s{wc.scale}_seed{wc.seed}",
    script:
        "../scripts/train.py"


rule training_curves:
    """Loss curves of every trained model."""
    input:
        [f"{model_dir(*j)}/log.csv" for j in training_jobs()],
    output:
        **outputs("training_curves"),
    log:
        "results/logs/training_curves.log",
    params:
        code=code("training_curves.py"),
    script:
        "../scripts/training_curves.py"


rule validation_table:
    """Offline validation of every model on the held-out split: loss, open-loop error,
    branch accuracy, image reliance, vision probe (final step), and its curves."""
    input:
        [f"{model_dir(*j)}/validation.json" for j in training_jobs()],
    output:
        **outputs("validation"),
        **outputs("validation_curves"),
    log:
        "results/logs/validation_table.log",
    params:
        code=code("validation_table.py"),
    script:
        "../scripts/validation_table.py"


rule train_all:
    """Target: the whole training grid, its curves and its validation table."""
    input:
        all_model_paths(),
        rules.training_curves.output,
        rules.validation_table.output,
