# Mechanistic diagnostics (paper Sec. 4, App. D): one Standard "diagnosis" model per policy
# family trained on every task of `mech.suite` (default: all ten Goal tasks, so the readout
# has ten candidates), its rollouts and behaviour labels, and three analyses per model --
# the scene-matched readout of the executed task, single-call patching and persistent
# injection -- with their tables and the readout figure.
#
# Target `mech`.  It is NOT part of `all`, by choice: a diagnostic with models of its own (two
# more trainings, their rollouts and the injection grid; 36 CPU-minutes measured at 29e5ad9),
# kept out so that `all` is the main study and the layout study (docs/mech.md).

MECH = config["mech"]
MECH_SUITE = MECH["suite"]
MECH_TASKS = list(task_names(MECH_SUITE)[: MECH["tasks"]])
MECH_CELLS = [c for c in CELLS if c in MECH["cells"]]
MECH_EPISODE_CELLS = [c for c in CELLS if c in set(MECH_CELLS) | {"id"}]
MECH_ARCHS = list(MECH["archs"])
MECH_SEED = MECH["train_seed"]
MECH_TABLES = ("mech_readout", "mech_patching", "mech_specificity", "mech_injection")


def mech_episode_path(cell):
    return f"results/mech/episodes/{MECH_SUITE}/{cell}.hdf5"


def mech_model_dir(arch):
    return f"results/mech/models/{arch}/standard/s100/seed{MECH_SEED}"


def mech_demo_paths(wildcards=None):
    return [demo_path(MECH_SUITE, t) for t in MECH_TASKS]


def mech_model_info(wc):
    return {"arch": wc.arch, "method": "standard", "scale": 100, "seed": MECH_SEED}


def mech_table_paths():
    return [f"results/tables/{n}.{e}" for n in MECH_TABLES for e in ("csv", "md", "tex")]


rule mech_episodes:
    """Stored episodes of one cell of the diagnosis suite, every diagnosis task."""
    output:
        f"results/mech/episodes/{MECH_SUITE}/{{cell}}.hdf5",
    log:
        f"results/logs/mech/episodes_{MECH_SUITE}_{{cell}}.log",
    threads: 1
    resources:
        mem_mb=1500,
        runtime=30,
    params:
        code=code("eval_episodes.py"),
        suite=MECH_SUITE,
        cell=lambda wc: wc.cell,
        tasks=MECH_TASKS,
        n=MECH["episodes_per_task"],
        seed=config["seed"],
        **sim_params(),
    script:
        "../scripts/eval_episodes.py"


rule mech_embeddings:
    """Frozen-LM embeddings of the diagnosis tasks' instructions and every text their episodes deliver."""
    input:
        [mech_episode_path(c) for c in MECH_EPISODE_CELLS],
    output:
        "results/mech/language/embeddings.npz",
    log:
        "results/logs/mech/embeddings.log",
    threads: 1
    resources:
        mem_mb=2000,
        runtime=10,
    params:
        code=code("embed_instructions.py"),
        suites=[MECH_SUITE],
        tasks_per_suite={MECH_SUITE: MECH["tasks"]},
    script:
        "../scripts/embed_instructions.py"


rule mech_subsets:
    """The 100% training pool and the held-out split of the diagnosis tasks' demos."""
    input:
        mech_demo_paths,
    output:
        "results/mech/subsets/subsets.json",
    log:
        "results/logs/mech/subsets.log",
    params:
        code=code("data_subsets.py"),
        demos_per_task=config["training"]["demos_per_task"],
        heldout_per_task=config["training"]["heldout_per_task"],
        scales=[100],
        seed=config["seed"],
    script:
        "../scripts/data_subsets.py"


rule mech_train:
    """One diagnosis model: Standard, 100% data, the training recipe of the grid."""
    input:
        demos=mech_demo_paths,
        subsets="results/mech/subsets/subsets.json",
        embeddings="results/mech/language/embeddings.npz",
    output:
        policy=f"{mech_model_dir('{arch}')}/policy.pt",
        log_csv=f"{mech_model_dir('{arch}')}/log.csv",
        config=f"{mech_model_dir('{arch}')}/config.json",
        versions=f"{mech_model_dir('{arch}')}/versions.json",
        validation=f"{mech_model_dir('{arch}')}/validation.json",
    log:
        "results/logs/mech/train_{arch}.log",
    benchmark:
        "results/benchmarks/mech/train_{arch}.tsv"
    threads: config["training"]["threads"]
    priority: 10  # a training job: before any short job (docs/performance.md: Scheduling)
    resources:
        mem_mb=config["training"]["mem_mb"],
        runtime=config["training"]["runtime"],
        gpu=config["training"]["gpus"],
    params:
        code=code("mech_train.py"),
        arch=lambda wc: wc.arch,
        seed=MECH_SEED,
        **train_params(),
        work_dir=lambda wc: f"results/work/mech/train_{wc.arch}_seed{MECH_SEED}",
    script:
        "../scripts/mech_train.py"


rule mech_evaluate:
    """Roll out one diagnosis model on the diagnosis suite's stored episodes."""
    input:
        policy=f"{mech_model_dir('{arch}')}/policy.pt",
        episodes=[mech_episode_path(c) for c in MECH_CELLS],
        embeddings="results/mech/language/embeddings.npz",
    output:
        "results/mech/eval/{arch}.parquet",
    log:
        "results/logs/mech/eval_{arch}.log",
    benchmark:
        "results/benchmarks/mech/eval_{arch}.tsv"
    threads: EVAL["threads"]
    resources:
        mem_mb=EVAL["mem_mb"],
        runtime=120,
    params:
        code=code("evaluate.py"),
        model_info=mech_model_info,
        **rollout_params(),
        seed=config["seed"],
    script:
        "../scripts/evaluate.py"


rule mech_labels:
    """Automatic behaviour labels of one diagnosis model's rollouts (other-task retrievals = queries)."""
    input:
        records="results/mech/eval/{arch}.parquet",
        demos=mech_demo_paths,
    output:
        "results/mech/labels/{arch}.parquet",
    log:
        "results/logs/mech/labels_{arch}.log",
    threads: 1
    resources:
        mem_mb=2000,
        runtime=30,
    params:
        code=code("labels.py"),
        max_per_task=config["training"]["demos_per_task"],
        metric="euclid",
        trained_tasks=MECH_TASKS,
    script:
        "../scripts/labels.py"


# The readout (scene-matched readout of the executed task) and single-call patching (toward
# each candidate's cache) of one diagnosis model: the same inputs and settings, generated
# like report.smk's rules.  One script serves both and reads the analysis from the rule's
# name (Snakemake evaluates `script:` when the job runs, so a loop variable there would
# name the last iteration's script for every rule).
for _k in ("readout", "patching"):
    rule:
        name:
            f"mech_{_k}"
        input:
            policy=f"{mech_model_dir('{arch}')}/policy.pt",
            records="results/mech/eval/{arch}.parquet",
            labels="results/mech/labels/{arch}.parquet",
            episodes=[mech_episode_path(c) for c in MECH_CELLS],
            demos=mech_demo_paths,
            embeddings="results/mech/language/embeddings.npz",
        output:
            f"results/mech/{_k}/{{arch}}.parquet",
        log:
            f"results/logs/mech/{_k}_{{arch}}.log",
        benchmark:
            f"results/benchmarks/mech/{_k}_{{arch}}.tsv"
        threads: 1
        resources:
            mem_mb=EVAL["mem_mb"],
            runtime=60,
        params:
            code=code("mech_analysis.py"),
            suite=MECH_SUITE,
            tasks=MECH_TASKS,
            min_queries=MECH["min_queries"],
            max_per_task=config["training"]["demos_per_task"],
            **rollout_params(only=("settle_steps",)),
            seed=config["seed"],
            model_info=mech_model_info,
        script:
            "../scripts/mech_analysis.py"


rule mech_injection:
    """Persistent injection: every valid (source, target) pair of the diagnosis suite, N rollouts
    per condition, one diagnosis model."""
    input:
        policy=f"{mech_model_dir('{arch}')}/policy.pt",
        episodes=mech_episode_path("id"),
        embeddings="results/mech/language/embeddings.npz",
    output:
        records="results/mech/injection/{arch}_records.parquet",
        outcomes="results/mech/injection/{arch}.parquet",
    log:
        "results/logs/mech/injection_{arch}.log",
    benchmark:
        "results/benchmarks/mech/injection_{arch}.tsv"
    threads: EVAL["threads"]
    resources:
        mem_mb=EVAL["mem_mb"],
        runtime=120,
    params:
        code=code("mech_injection.py"),
        suite=MECH_SUITE,
        tasks=MECH_TASKS,
        n_rollouts=MECH["injection_rollouts"],
        model_info=mech_model_info,
        **rollout_params(),
        seed=config["seed"],
    script:
        "../scripts/mech_injection.py"


rule mech_readout_table:
    """Executed-task recovery per diagnosis model, measure and representation (Wilson 95%)."""
    input:
        [f"results/mech/readout/{a}.parquet" for a in MECH_ARCHS],
    output:
        **outputs("mech_readout"),
    log:
        "results/logs/mech/readout_table.log",
    params:
        code=code("mech_tables.py"),
        what="readout",
        alpha=STATS["alpha"],
    script:
        "../scripts/mech_tables.py"


rule mech_readout_figure:
    """The paper's Figure kv_executed_task for every diagnosis model."""
    input:
        [f"results/mech/readout/{a}.parquet" for a in MECH_ARCHS],
    output:
        **outputs("mech_kv_executed_task"),
    log:
        "results/logs/mech/readout_figure.log",
    resources:
        mem_mb=2000,
    params:
        code=code("mech_tables.py"),
        what="figure",
    script:
        "../scripts/mech_tables.py"


rule mech_patching_table:
    """L2 improvement toward the target expert and target specificity of single-call patches."""
    input:
        [f"results/mech/patching/{a}.parquet" for a in MECH_ARCHS],
    output:
        **outputs("mech_patching"),
        **outputs("mech_specificity", prefix="spec_"),
    log:
        "results/logs/mech/patching_table.log",
    params:
        code=code("mech_tables.py"),
        what="patching",
        B=STATS["bootstrap"],
        seed=STATS["seed"],
        alpha=STATS["alpha"],
    script:
        "../scripts/mech_tables.py"


rule mech_injection_table:
    """Persistent-injection outcomes per diagnosis model."""
    input:
        [f"results/mech/injection/{a}.parquet" for a in MECH_ARCHS],
    output:
        **outputs("mech_injection"),
    log:
        "results/logs/mech/injection_table.log",
    params:
        code=code("mech_tables.py"),
        what="injection",
    script:
        "../scripts/mech_tables.py"


rule mech:
    """Target: the mechanistic diagnostics (diagnosis models, readout, patching, injection;
    tables and figure). Not part of `all`."""
    input:
        mech_table_paths(),
        "results/figures/mech_kv_executed_task.png",
        "results/figures/mech_kv_executed_task.pdf",
