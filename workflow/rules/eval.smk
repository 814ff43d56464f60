# Stage 4: perturbation-cell evaluation -- stored episodes, the oracle check, and
# rollouts of every trained model (paper Sec. 2, App. A, App. B).

EVAL = config["eval"]


def episode_path(suite, cell):
    return f"results/episodes/{suite}/{cell}.hdf5"


def all_episode_paths():
    return [episode_path(s, c) for s in SUITES for c in EVAL["cells"]]


def eval_path(arch, method, scale, seed, suite):
    return f"results/eval/{arch}/{method}/s{scale}/seed{seed}/{suite}.parquet"


def all_eval_paths():
    return [eval_path(*j, s) for j in training_jobs() for s in SUITES]


def replay_eval_paths():
    """The replay reference's records, one file per suite."""
    return [f"results/eval/replay/{s}.parquet" for s in SUITES]


rule eval_episodes:
    """Stored episodes of one suite and cell: initial state, delivered instruction, goal."""
    output:
        "results/episodes/{suite}/{cell}.hdf5",
    log:
        "results/logs/eval_episodes/{suite}_{cell}.log",
    benchmark:
        "results/benchmarks/eval_episodes/{suite}_{cell}.tsv"
    threads: 1
    resources:
        mem_mb=1500,
        runtime=30,
    params:
        code=code("eval_episodes.py"),
        suite=lambda wc: wc.suite,
        cell=lambda wc: wc.cell,
        tasks=lambda wc: task_ids(wc.suite),
        n=EVAL["episodes_per_task"],
        seed=config["seed"],
        **sim_params(),
    script:
        "../scripts/eval_episodes.py"


rule oracle_suite:
    """The instruction-parsing oracle on every stored episode of one suite."""
    input:
        lambda wc: [episode_path(wc.suite, c) for c in EVAL["cells"]],
    output:
        "results/oracle/{suite}.csv",
    log:
        "results/logs/oracle/{suite}.log",
    benchmark:
        "results/benchmarks/oracle/{suite}.tsv"
    threads: 1
    resources:
        mem_mb=1500,
        runtime=60,
    params:
        code=code("oracle_suite.py"),
    script:
        "../scripts/oracle_suite.py"


rule oracle_check:
    """Oracle success per suite x cell; a cell below 90% is a broken cell."""
    input:
        [f"results/oracle/{s}.csv" for s in SUITES],
    output:
        **outputs("oracle_check"),
    log:
        "results/logs/oracle_check.log",
    params:
        code=code("oracle_check.py"),
        min_rate=EVAL["oracle_min_rate"],
    script:
        "../scripts/oracle_check.py"


rule evaluate:
    """Roll out one trained model on the stored episodes of one suite."""
    input:
        policy=f"{MODEL_DIR}/policy.pt",
        episodes=lambda wc: [episode_path(wc.suite, c) for c in EVAL["cells"]],
        embeddings="results/language/embeddings.npz",
    output:
        "results/eval/{arch}/{method}/s{scale}/seed{seed}/{suite}.parquet",
    log:
        "results/logs/eval/{arch}_{method}_s{scale}_seed{seed}_{suite}.log",
    benchmark:
        "results/benchmarks/eval/{arch}_{method}_s{scale}_seed{seed}_{suite}.tsv"
    threads: EVAL["threads"]
    resources:
        mem_mb=EVAL["mem_mb"],
        runtime=120,
    params:
        code=code("evaluate.py"),
        model_info=lambda wc: {"arch": wc.arch, "method": wc.method, "scale": int(wc.scale), "seed": int(wc.seed)},
        **rollout_params(),
        seed=config["seed"],
    script:
        "../scripts/evaluate.py"


rule evaluate_replay:
    """The replay reference row: open-loop replay of the nearest training demonstration
    (nearest demonstrated instruction, then nearest initial layout) on one suite's episodes."""
    input:
        demos=all_demo_paths,
        subsets="results/subsets/subsets.json",
        episodes=lambda wc: [episode_path(wc.suite, c) for c in EVAL["cells"]],
        embeddings="results/language/embeddings.npz",
    output:
        "results/eval/replay/{suite}.parquet",
    log:
        "results/logs/eval/replay_{suite}.log",
    benchmark:
        "results/benchmarks/eval/replay_{suite}.tsv"
    threads: 1
    resources:
        mem_mb=EVAL["mem_mb"],
        runtime=60,
    params:
        code=code("evaluate_replay.py"),
        **rollout_params(without=("torch_threads",)),
        scale=config["stats"]["main_scale"],
    script:
        "../scripts/evaluate_replay.py"


rule eval_all:
    """Target: the oracle check, the records of every model and their labels."""
    input:
        rules.oracle_check.output,
        all_eval_paths(),
        replay_eval_paths(),
        "results/tables/behaviour_labels.csv",
        "results/tables/stress_probe.csv",


def label_path(arch, method, scale, seed, suite):
    return f"results/labels/{arch}/{method}/s{scale}/seed{seed}/{suite}.parquet"


def all_label_paths():
    return [label_path(*j, s) for j in training_jobs() for s in SUITES]


rule labels:
    """Automatic behaviour labels of one model's rollouts on one suite (not human labels)."""
    input:
        records="results/eval/{arch}/{method}/s{scale}/seed{seed}/{suite}.parquet",
        demos=lambda wc: [demo_path(wc.suite, t) for t in task_ids(wc.suite)],
    output:
        "results/labels/{arch}/{method}/s{scale}/seed{seed}/{suite}.parquet",
    log:
        "results/logs/labels/{arch}_{method}_s{scale}_seed{seed}_{suite}.log",
    benchmark:
        "results/benchmarks/labels/{arch}_{method}_s{scale}_seed{seed}_{suite}.tsv"
    threads: 1
    resources:
        mem_mb=2000,
        runtime=30,
    params:
        code=code("labels.py"),
        max_per_task=config["training"]["demos_per_task"],
        metric="euclid",
        trained_tasks=lambda wc: task_ids(wc.suite),
    script:
        "../scripts/labels.py"


rule label_table:
    """Behaviour-label shares with Wilson intervals, per suite x method x cell; the three-way
    summary of the counterfactual cells; trajectory-vs-choice label agreement."""
    input:
        all_label_paths(),
    output:
        **outputs("behaviour_labels"),
        **outputs("label_threeway", prefix="threeway_"),
        **outputs("label_agreement", prefix="agreement_"),
    log:
        "results/logs/label_table.log",
    params:
        code=code("label_table.py"),
        alpha=config["stats"]["alpha"],
    script:
        "../scripts/label_table.py"


# ---- the swap-and-shift stress probe (paper App. C.3): the named object and another one
# exchanged, the other one shifted 10 cm; which object does the policy grasp?
def stress_suites():
    """Configured suites with at least one task the stress probe applies to."""
    from ectlab.eval.pipeline import stress_tasks
    return [s for s in SUITES if stress_tasks(s, task_ids(s))]


def stress_paths():
    return [f"results/stress/{a}/{m}/s{sc}/seed{sd}/{s}.parquet"
            for a, m, sc, sd in training_jobs() for s in stress_suites()]


rule stress_episodes:
    """Stored swap-and-shift probe episodes of one suite (its applicable tasks)."""
    output:
        "results/episodes/{suite}/stress.hdf5",
    log:
        "results/logs/eval_episodes/{suite}_stress.log",
    threads: 1
    resources:
        mem_mb=1500,
        runtime=30,
    params:
        code=code("stress_episodes.py"),
        suite=lambda wc: wc.suite,
        tasks=lambda wc: task_ids(wc.suite),
        n=EVAL["episodes_per_task"],
        seed=config["seed"],
        **sim_params(),
    script:
        "../scripts/stress_episodes.py"


rule stress_eval:
    """Roll out one trained model on one suite's stress-probe episodes."""
    input:
        policy=f"{MODEL_DIR}/policy.pt",
        episodes=lambda wc: [f"results/episodes/{wc.suite}/stress.hdf5"],
        embeddings="results/language/embeddings.npz",
    output:
        "results/stress/{arch}/{method}/s{scale}/seed{seed}/{suite}.parquet",
    log:
        "results/logs/stress/{arch}_{method}_s{scale}_seed{seed}_{suite}.log",
    benchmark:
        "results/benchmarks/stress/{arch}_{method}_s{scale}_seed{seed}_{suite}.tsv"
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


rule stress_table:
    """Stress-probe choices per model and suite (slot object vs named object), Wilson 95%."""
    input:
        records=stress_paths(),
        episodes=[f"results/episodes/{s}/stress.hdf5" for s in stress_suites()],
    output:
        **outputs("stress_probe"),
    log:
        "results/logs/stress_table.log",
    params:
        code=code("stress_table.py"),
    script:
        "../scripts/stress_table.py"


# ---- targeted probes (paper App. C): named perturbation rules, choice labels per rule
def probe_jobs():
    """The first seed of every (arch, method) at the main data scale (none if probes are off)."""
    if not EVAL["probe_episodes_per_rule"]:
        return []
    seen, out = set(), []
    for arch, method, scale, seed in training_jobs():
        if scale == config["stats"]["main_scale"] and (arch, method) not in seen:
            seen.add((arch, method))
            out.append((arch, method, scale, seed))
    return out


def probe_paths():
    return [f"results/probes/{a}/{m}/s{sc}/seed{sd}/{s}.parquet" for a, m, sc, sd in probe_jobs() for s in SUITES]


rule probe_episodes:
    """Stored targeted-probe episodes of one suite: every rule, every task."""
    output:
        "results/episodes/{suite}/probe.hdf5",
    log:
        "results/logs/eval_episodes/{suite}_probe.log",
    threads: 1
    resources:
        mem_mb=1500,
        runtime=30,
    params:
        code=code("probe_episodes.py"),
        suite=lambda wc: wc.suite,
        tasks=lambda wc: task_ids(wc.suite),
        n=EVAL["probe_episodes_per_rule"],
        seed=config["seed"],
        **sim_params(),
    script:
        "../scripts/probe_episodes.py"


rule probe_eval:
    """Roll out one model on one suite's targeted probes."""
    input:
        policy=f"{MODEL_DIR}/policy.pt",
        episodes=lambda wc: [f"results/episodes/{wc.suite}/probe.hdf5"],
        embeddings=["results/language/embeddings.npz", "results/language/probe_embeddings.npz"],
    output:
        "results/probes/{arch}/{method}/s{scale}/seed{seed}/{suite}.parquet",
    log:
        "results/logs/probes/{arch}_{method}_s{scale}_seed{seed}_{suite}.log",
    benchmark:
        "results/benchmarks/probes/{arch}_{method}_s{scale}_seed{seed}_{suite}.tsv"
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


rule probe_table:
    """Choice-label shares per model, suite and probe rule, with the retrieval-like share over
    all rules and over the rules where the familiar behaviour is not valid."""
    input:
        probe_paths(),
    output:
        **outputs("probe_labels"),
    log:
        "results/logs/probe_table.log",
    params:
        code=code("probe_table.py"),
        trained_tasks={s: task_ids(s) for s in SUITES},
    script:
        "../scripts/probe_table.py"


# ---- bring your own policy (ectlab.eval.external): config external_policies
# (importable: factory + kwargs; served elsewhere: remote + keys, ectlab.eval.remote)
from ectlab.eval.external import external_spec

EXTERNAL = {p["name"]: external_spec(p) for p in config["external_policies"]}


def external_paths():
    return [f"results/eval/external/{n}/{s}.parquet" for n in EXTERNAL for s in SUITES]


rule evaluate_external:
    """Roll out one configured external policy on the stored episodes of one suite."""
    input:
        episodes=lambda wc: [episode_path(wc.suite, c) for c in EVAL["cells"]],
    output:
        "results/eval/external/{name}/{suite}.parquet",
    log:
        "results/logs/eval/external_{name}_{suite}.log",
    benchmark:
        "results/benchmarks/eval/external_{name}_{suite}.tsv"
    threads: EVAL["threads"]
    resources:
        mem_mb=EVAL["mem_mb"],
        runtime=120,
    params:
        code=code("evaluate_external.py"),
        policy=lambda wc: EXTERNAL[wc.name][0],
        kwargs=lambda wc: EXTERNAL[wc.name][1],
        **rollout_params(without=("torch_threads",)),
    script:
        "../scripts/evaluate_external.py"


rule external_table:
    """Success per external policy, suite and cell (Wilson 95%) and its retrieval-like choices."""
    input:
        external_paths(),
    output:
        **outputs("external_policies"),
    log:
        "results/logs/external_table.log",
    params:
        code=code("external_table.py"),
    script:
        "../scripts/external_table.py"


def video_dirs():
    """Filmstrip and video folders: the first seed of every method at 100% data, per architecture and suite."""
    seen, out = set(), []
    for arch, method, scale, seed in training_jobs():
        if scale == 100 and (arch, method) not in seen:
            seen.add((arch, method))
            out += [f"results/videos/{arch}/{method}/s{scale}/seed{seed}/{s}" for s in SUITES]
    return out


rule filmstrips:
    """Rollout filmstrips (PNG) and videos (mp4) of one model: fixed episode ids, every task and
    cell of one suite; both in the report."""
    input:
        policy=f"{MODEL_DIR}/policy.pt",
        episodes=lambda wc: [episode_path(wc.suite, c) for c in EVAL["cells"]],
        embeddings="results/language/embeddings.npz",
    output:
        report(
            directory("results/videos/{arch}/{method}/s{scale}/seed{seed}/{suite}"),
            patterns=["{rollout}.{file,png|mp4}"],
            caption="../report/rollouts.rst",
            category="Rollouts",
            subcategory="{arch} {method} s{scale} seed{seed}",
            labels={"suite": "{suite}", "rollout": "{rollout}", "file": "{file}"},
        ),
    log:
        "results/logs/filmstrips/{arch}_{method}_s{scale}_seed{seed}_{suite}.log",
    threads: 1
    resources:
        mem_mb=EVAL["mem_mb"],
        runtime=30,
    params:
        code=code("filmstrips.py"),
        episode_ids=[0],
        n_frames=8,
        video=True,
        video_size=256,
        **rollout_params(without=("n_envs",)),
        seed=config["seed"],
    script:
        "../scripts/filmstrips.py"
