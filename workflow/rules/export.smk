# Export: the demonstrations and counterparts as a LeRobot dataset (format v3.0), for
# training LeRobot policies on ectlab data.  A named target, not part of `all`:
#   snakemake -j2 results/export/lerobot/meta/info.json
# The whole dataset directory results/export/lerobot/ is written (and replaced) by the
# job; meta/info.json stands for it.


rule export_lerobot:
    """Demos + counterparts (linked by the pair index) as a LeRobot v3.0 dataset."""
    input:
        demos=all_demo_paths(),
        counterparts=all_counterpart_paths("demos"),
        pairs="results/counterparts/pair_index.csv",
    output:
        "results/export/lerobot/meta/info.json",
    log:
        "results/logs/export_lerobot.log",
    resources:
        mem_mb=4000,
    params:
        code=code("export_lerobot.py"),
        fps=config["sim"]["control_hz"],
        repo_id="ectlab/default",
    script:
        "../scripts/export_lerobot.py"
