# Stage 1: scripted-expert demonstrations, their summary table and a figure of
# the scenes.


rule demos:
    """Collect n_per_task successful expert demonstrations for one task."""
    output:
        "results/demos/{suite}/{task}.hdf5",
    log:
        "results/logs/demos/{suite}/{task}.log",
    benchmark:
        "results/benchmarks/demos/{suite}/{task}.tsv"
    threads: config["resources"]["demo_threads"]
    resources:
        mem_mb=2000,
        runtime=60,
    params:
        code=code("demos.py"),
        suite=lambda wc: wc.suite,
        task=lambda wc: wc.task,
        n_per_task=config["demos"]["n_per_task"],
        max_attempts=config["demos"]["max_attempts_factor"] * config["demos"]["n_per_task"],
        layout_noise=config["demos"]["layout_noise"],
        waypoint_noise=config["demos"]["waypoint_noise"],
        action_noise=config["demos"]["action_noise"],
        **sim_params(),
        seed=lambda wc: task_seed(wc.suite, wc.task),
    script:
        "../scripts/demos.py"


rule demo_stats:
    """Attempts, successes and episode lengths per task."""
    input:
        all_demo_paths,
    output:
        **outputs("demo_stats"),
    log:
        "results/logs/demo_stats.log",
    params:
        code=code("demo_stats.py"),
    script:
        "../scripts/demo_stats.py"


rule scenes_figure:
    """One rendered scene per task."""
    input:
        all_demo_paths,
    output:
        **outputs("scenes"),
    log:
        "results/logs/scenes_figure.log",
    resources:
        mem_mb=2000,
    params:
        code=code("scenes_figure.py"),
    script:
        "../scripts/scenes_figure.py"


rule demos_all:
    """Target: everything of the demonstration stage."""
    input:
        rules.demo_stats.output,
        rules.scenes_figure.output,
