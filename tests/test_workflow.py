"""The Snakemake workflow parses, plans the expected jobs, and refuses a
malformed configuration before scheduling anything."""

from __future__ import annotations

import os
import re
import shutil
import atexit
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest
import yaml
from conftest import find_snakemake, require_snakemake

REPO = Path(__file__).resolve().parents[1]
SNAKEMAKE = find_snakemake()
RULES = ["demos", "demo_stats", "scenes_figure", "counterparts", "pair_index", "counterpart_yield",
         "counterpart_separability", "conditional_support_figure", "counterpart_filmstrip", "embed_instructions", "data_subsets", "train",
         "training_curves", "validation_table", "eval_episodes", "oracle_suite", "oracle_check", "evaluate",
         "evaluate_replay", "labels", "label_table", "all"]
N_SUITES = 4


@pytest.fixture(scope="module", autouse=True)
def _snakemake_present():
    """Skip the module without snakemake, fail it under CI (tests/conftest.py)."""
    require_snakemake()


_WORKDIR: list[Path] = []


def workdir() -> Path:
    """A pristine copy of the workflow (no results/, no .snakemake/), made once per run,
    so dry runs plan the full DAG whatever the checkout has already built."""
    if not _WORKDIR:
        d = Path(tempfile.mkdtemp(prefix="ectlab-workflow-"))
        atexit.register(shutil.rmtree, d, True)
        shutil.copy(REPO / "Snakefile", d / "Snakefile")
        shutil.copytree(REPO / "workflow", d / "workflow")
        shutil.copytree(REPO / "config", d / "config")
        _WORKDIR.append(d)
    return _WORKDIR[0]


_RUNS: dict[tuple[str, ...], subprocess.CompletedProcess] = {}


def snakemake(*args: str, timeout: int = 300) -> subprocess.CompletedProcess:
    """Run snakemake in a pristine copy of the workflow and return the finished process.

    Dry runs only read the workflow and its config files (the copy never gets results), so
    one with the same arguments is run once per session and its result reused: the smoke
    config's plan of ``all``, which three tests read, costs one Snakemake start instead
    of three (each ~20 s idle, ~110 s on a busy 2-core machine).  Config files the tests
    write go to their own tmp_path, so different contents never share arguments."""
    if "-n" in args and args in _RUNS:
        return _RUNS[args]
    env = dict(os.environ)
    env.pop("MUJOCO_GL", None)
    res = subprocess.run(
        [SNAKEMAKE, *args],
        cwd=workdir(), env=env, capture_output=True, text=True, timeout=timeout,
    )
    if "-n" in args:
        _RUNS[args] = res
    return res


def job_counts(output: str) -> dict[str, int]:
    """Parse Snakemake's 'Job stats' table into {rule: count}."""
    counts = {}
    block = output.split("Job stats:", 1)[1]
    for line in block.splitlines()[3:]:
        m = re.fullmatch(r"(\S+)\s+(\d+)", line.strip())
        if not m:
            break
        counts[m.group(1)] = int(m.group(2))
    return counts


@pytest.mark.parametrize(
    "args, n_tasks",
    [
        ((), 2 + 5),  # default config/config.yaml: spatial (2 tasks) + goal (5 tasks)
        (("--configfile", "config/smoke.yaml"), 4 * 1),
        (("--configfile", "config/paper.yaml"), 4 * 10),
    ],
    ids=["default", "smoke", "paper"],
)
def test_dry_run(args, n_tasks):
    res = snakemake("-n", "all", *args)
    out = res.stdout + res.stderr
    assert res.returncode == 0, out
    for rule in RULES:
        assert re.search(rf"^rule {rule}:", out, re.M), f"rule {rule!r} not planned:\n{out}"
    counts = job_counts(out)
    assert counts["demos"] == counts["counterparts"] == n_tasks
    assert counts["demo_stats"] == counts["scenes_figure"] == counts["all"] == 1


def test_dry_run_single_target():
    res = snakemake("-n", "results/tables/demo_stats.csv", "--configfile", "config/smoke.yaml")
    out = res.stdout + res.stderr
    assert res.returncode == 0, out
    counts = job_counts(out)
    assert counts == {"demos": N_SUITES, "demo_stats": 1, "total": N_SUITES + 1}


def test_dry_run_stage_target():
    res = snakemake("-n", "demos_all", "--configfile", "config/smoke.yaml")
    assert res.returncode == 0, res.stderr
    assert job_counts(res.stdout + res.stderr)["demos_all"] == 1


def test_partial_configfile_is_merged_over_default(tmp_path):
    cfg = tmp_path / "two_goal_tasks.yaml"
    cfg.write_text(yaml.safe_dump({"suites": ["goal"], "tasks_per_suite": 2}))
    res = snakemake("-n", "all", "--configfile", str(cfg))
    out = res.stdout + res.stderr
    assert res.returncode == 0, out
    assert job_counts(out)["demos"] == 2
    assert "results/demos/goal/goal_00.hdf5" in out


@pytest.mark.parametrize(
    "bad, key",
    [
        ({"demos": {"n_per_task": -3}}, "demos.n_per_task"),
        ({"demos": {"n_per_tsak": 3}}, "demos.n_per_tsak"),
        ({"sim": {"image_size": "large"}}, "sim.image_size"),
        ({"suites": ["spatial", "spatail"]}, "suites[1]"),
    ],
)
def test_malformed_config_aborts_before_any_job(tmp_path, bad, key):
    cfg = tmp_path / "bad.yaml"
    cfg.write_text(yaml.safe_dump(bad))
    res = snakemake("-n", "all", "--configfile", str(cfg))
    assert res.returncode != 0
    assert f"config key '{key}'" in res.stderr, res.stderr
    out = res.stdout + res.stderr
    assert "Building DAG" not in out
    assert not re.search(r"^rule \w+:", out, re.M)


def test_per_suite_task_counts(tmp_path):
    cfg = tmp_path / "goal5.yaml"
    cfg.write_text(yaml.safe_dump({"tasks_per_suite": {"goal": 3}}))  # merges into the default
    res = snakemake("-n", "all", "--configfile", str(cfg))
    out = res.stdout + res.stderr
    assert res.returncode == 0, out
    assert job_counts(out)["demos"] == 2 + 3
    assert "results/demos/goal/goal_02.hdf5" in out and "results/demos/goal/goal_03.hdf5" not in out
    assert "results/demos/spatial/spatial_02.hdf5" not in out


def test_mech_target_is_separate_from_all():
    """`mech` plans the diagnosis models and the three analyses; `all` plans none of them."""
    res = snakemake("-n", "mech", "--configfile", "config/smoke.yaml")
    out = res.stdout + res.stderr
    assert res.returncode == 0, out
    counts = job_counts(out)
    for rule in ("mech_train", "mech_evaluate", "mech_labels", "mech_readout", "mech_patching", "mech_injection"):
        assert counts[rule] == 2, (rule, counts)           # one per family
    assert counts["mech"] == counts["mech_readout_table"] == counts["mech_readout_figure"] == 1
    n_tasks = yaml.safe_load((REPO / "config" / "smoke.yaml").read_text())["mech"]["tasks"]
    assert counts["demos"] == n_tasks                       # the diagnosis suite's tasks, nothing of the grid
    assert f"results/demos/goal/goal_{n_tasks - 1:02d}.hdf5" in out and "train" not in counts
    res = snakemake("-n", "all", "--configfile", "config/smoke.yaml")
    assert res.returncode == 0, res.stderr
    assert not re.search(r"^rule mech", res.stdout + res.stderr, re.M)


def test_layout_study_is_part_of_all_unless_switched_off(tmp_path):
    """`all` plans the layout study's every model (table, figure, oracle check);
    layout_study.in_all = false leaves it to its own target."""
    res = snakemake("-n", "all", "--configfile", "config/smoke.yaml")
    out = res.stdout + res.stderr
    assert res.returncode == 0, out
    counts = job_counts(out)
    from ectlab.layout_study.budgets import model_names
    assert counts["layout_train"] == counts["layout_evaluate"] == len(model_names(True, True)) == 8
    assert counts["layout_table"] == counts["layout_figure"] == counts["layout_oracle"] == 1
    smoke = yaml.safe_load((REPO / "config" / "smoke.yaml").read_text())
    smoke["layout_study"]["in_all"] = False
    off = tmp_path / "off.yaml"
    off.write_text(yaml.safe_dump(smoke))
    res = snakemake("-n", "all", "--configfile", str(off))
    out = res.stdout + res.stderr
    assert res.returncode == 0, out
    assert not re.search(r"^rule layout_", out, re.M)
    res = snakemake("-n", "layout_study", "--configfile", str(off))
    assert res.returncode == 0, res.stderr
    assert job_counts(res.stdout + res.stderr)["layout_table"] == 1


def test_every_script_directive_is_a_plain_string():
    """Snakemake evaluates a `script:` path when the job runs, not when the rule is defined:
    an f-string or expression there (e.g. a loop variable) would make every rule of a loop
    run the last iteration's script.  Every `script:` must be one plain string literal."""
    import re
    bad = []
    for smk in sorted((REPO / "workflow" / "rules").glob("*.smk")):
        lines = smk.read_text().splitlines()
        for i, line in enumerate(lines):
            if line.strip() == "script:":
                arg = lines[i + 1].strip()
                if not re.fullmatch(r'"\.\./scripts/[\w.]+\.py"', arg):
                    bad.append(f"{smk.name}:{i + 2}: {arg}")
            elif re.match(r"\s*script:\s*\S", line):
                bad.append(f"{smk.name}:{i + 1}: {line.strip()}")
    assert not bad, bad
