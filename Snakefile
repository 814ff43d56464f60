# ectlab -- Equivariant Counterfactual Training pipeline.
#
# This file is deliberately thin: it validates the configuration and pulls in
# the rule files under workflow/rules/.  All logic lives in the `ectlab`
# package; rule scripts under workflow/scripts/ only forward arguments.

import os
import sys

from snakemake.utils import min_version

from ectlab.config import ConfigError, validate_config

min_version("8.0")

# Headless rendering: the pipeline selects the GL backend itself, so callers
# need not; an explicit MUJOCO_GL in the caller's environment still wins.
# Jobs inherit this environment.
os.environ.setdefault("MUJOCO_GL", "egl")


configfile: "config/config.yaml"


report: "workflow/report/workflow.rst"


# Validate (and fill defaults) before any rule is defined, so a malformed
# config aborts the run -- exit status 1, message on stderr, no traceback --
# naming the offending key.
try:
    config.update(validate_config(config))
except ConfigError as exc:
    sys.exit(f"ectlab: invalid configuration:\n{exc}")


include: "workflow/rules/common.smk"
include: "workflow/rules/demos.smk"
include: "workflow/rules/counterparts.smk"
include: "workflow/rules/train.smk"
include: "workflow/rules/eval.smk"
include: "workflow/rules/report.smk"
include: "workflow/rules/export.smk"
include: "workflow/rules/mech.smk"    # target `mech` (not part of `all`)
include: "workflow/rules/layout.smk"  # target `layout_study` (part of `all` unless layout_study.in_all is false)
include: "workflow/rules/rl.smk"      # target `rl` (not part of `all`)
include: "workflow/rules/posgen.smk"  # target `posgen` (part of `all` only with eval.posgen.in_all)


rule all:
    input:
        "results/tables/demo_stats.csv",
        "results/tables/demo_stats.md",
        "results/figures/scenes.png",
        "results/counterparts/pair_index.csv",
        "results/tables/counterpart_yield.csv",
        "results/tables/counterpart_yield.md",
        "results/tables/counterpart_separability.csv",
        "results/tables/counterpart_separability.md",
        "results/tables/object_counterpart_yield.md",
        "results/tables/object_counterpart_separability.md",
        "results/figures/conditional_support.png",
        "results/figures/counterpart_filmstrip.png",
        all_model_paths(),
        "results/figures/training_curves.png",
        "results/tables/validation.csv",
        "results/tables/validation.md",
        "results/figures/validation.png",
        "results/tables/oracle_check.csv",
        "results/tables/oracle_check.md",
        all_eval_paths(),
        video_dirs(),
        "results/tables/behaviour_labels.csv",
        "results/tables/behaviour_labels.md",
        "results/tables/label_threeway.md",
        "results/tables/label_agreement.md",
        "results/tables/stress_probe.md",
        "results/tables/probe_labels.md",
        ["results/tables/external_policies.md"] if config["external_policies"] else [],
        paper_table_paths(),
        paper_figure_paths(),
        "results/tables/provenance.json",
        rules.layout_study.input if config["layout_study"]["in_all"] else [],
        rules.posgen.input if config["eval"]["posgen"]["in_all"] else [],
    default_target: True


# Snakemake's job rate limiter (profiles/default: max-jobs-per-timespan) leaves a timer
# pending after each scheduling pass that had ready jobs waiting; Python waits for every
# pending timer before it exits.  When the run is over (done, failed or interrupted) they
# have nothing left to wake up, so cancel them: the run ends when its last job does, not
# up to one timespan later.  Only threading.Timer objects of this (the Snakemake) process
# are touched; jobs run in their own processes.
def _cancel_pending_timers(log=None):
    import threading

    for t in threading.enumerate():
        if isinstance(t, threading.Timer):
            t.cancel()


onsuccess:
    _cancel_pending_timers()


onerror:
    _cancel_pending_timers()
