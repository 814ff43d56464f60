"""A small end-to-end run of the whole workflow on the smoke config, then a second dry
run that finds nothing to do (only changed stages rerun)."""
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import pandas as pd
import pytest
from conftest import find_snakemake, require_snakemake

REPO = Path(__file__).resolve().parents[1]
SNAKEMAKE = find_snakemake()


@pytest.fixture(scope="module", autouse=True)
def _snakemake_present():
    """Skip the module without snakemake, fail it under CI (tests/conftest.py)."""
    require_snakemake()


def _run(cwd, *args, timeout=1800, env_extra=None):
    env = dict(os.environ)
    env.pop("MUJOCO_GL", None)
    env.update(env_extra or {})
    return subprocess.run([SNAKEMAKE, *args], cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)


def _copy_workflow(d: Path) -> Path:
    d.mkdir(parents=True, exist_ok=True)
    shutil.copy(REPO / "Snakefile", d / "Snakefile")
    for sub in ("workflow", "config", "profiles"):
        shutil.copytree(REPO / sub, d / sub)
    return d


@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory):
    d = _copy_workflow(tmp_path_factory.mktemp("e2e"))
    res = _run(d, "-j2", "all", "--configfile", "config/smoke.yaml")
    assert res.returncode == 0, res.stdout[-4000:] + res.stderr[-4000:]
    return d


def test_every_output_exists(smoke_run):
    r = smoke_run / "results"
    for p in ["tables/demo_stats.csv", "tables/demo_stats.md", "figures/scenes.png",
              "counterparts/pair_index.csv", "tables/counterpart_yield.csv", "tables/counterpart_yield.md",
              "tables/counterpart_separability.csv", "tables/counterpart_separability.md",
              "figures/conditional_support.png", "figures/counterpart_filmstrip.png",
              "language/embeddings.npz", "subsets/subsets.json", "figures/training_curves.png",
              "tables/oracle_check.csv", "tables/oracle_check.md",
              "tables/behaviour_labels.csv", "tables/behaviour_labels.md", "tables/validation.csv",
              "tables/validation.md", "figures/validation.png", "eval/replay/spatial.parquet",
              "tables/label_threeway.csv", "tables/label_agreement.csv", "tables/stress_probe.csv",
              "tables/stress_probe.md", "tables/probe_labels.csv", "tables/probe_labels.md"]:
        assert (r / p).is_file(), p
    stats = pd.read_csv(r / "tables/demo_stats.csv")
    assert len(stats) == 4 and (stats.successes == 3).all()      # 2 trained on + 1 held out
    models = sorted(str(p.relative_to(r / "models")) for p in (r / "models").rglob("policy.pt"))
    assert models == ["cross/standard/s100/seed0/policy.pt", "prefix/ect_data/s100/seed0/policy.pt",
                      "prefix/ect_loss/s100/seed0/policy.pt", "prefix/standard/s100/seed0/policy.pt",
                      "prefix/standard/s50/seed0/policy.pt"]
    for m in models:
        for suite in ("spatial", "object", "goal", "long"):
            rec = pd.read_parquet(r / "eval" / m.replace("policy.pt", f"{suite}.parquet"))
            assert sorted(rec.cell) == sorted(["id", "sem", "obj", "swap", "task", "env"])
            sem = rec.set_index("cell")
            assert sem.loc["sem", "instruction"] != sem.loc["id", "instruction"]    # delivered paraphrase
            assert sem.loc["swap", "instruction"] == sem.loc["id", "instruction"]
    val = pd.read_csv(r / "tables/validation.csv")
    assert len(val) == len(models) and val["heldout_loss"].notna().all()
    five = pd.read_csv(r / "tables/five_cell.csv")
    assert "replay" in set(five["method"])
    labels = pd.read_csv(r / "tables/behaviour_labels.csv")
    assert set(labels.label) == {"correct", "near_correct", "source_retrieval", "other_task_retrieval", "collapse"}
    shares = labels.groupby(["suite", "arch", "method", "scale", "cell"]).share.sum()
    assert (abs(shares - 1.0) < 1e-3).all()          # the five labels partition every cell
    lab = pd.read_parquet(r / "labels/prefix/standard/s100/seed0/goal.parquet")
    assert (lab.label_source == "choice").all() and lab.choice_label.notna().all()   # from simulator events
    three = pd.read_csv(r / "tables/label_threeway.csv")
    assert set(three.cell) == {"swap", "task"}
    assert (abs(three.groupby(["suite", "arch", "method", "scale", "cell"]).share.sum() - 1.0) < 1e-3).all()
    stress = pd.read_csv(r / "tables/stress_probe.csv")
    # spatial_00 (two identical bowls) and goal_00 (the drawer, no object named) have no probe
    assert set(stress.suite) == {"object", "long"}
    per_model = stress.groupby(["arch", "method", "scale", "seed", "suite"])
    assert len(per_model) == 2 * len(models) and (per_model.k.sum() == per_model.n.first()).all()
    probes = pd.read_csv(r / "tables/probe_labels.csv")     # first seed of each (arch, method) at 100%
    assert len(probes.groupby(["arch", "method"])) == 4 and set(probes.suite) == {"spatial", "object", "goal", "long"}
    per_rule = probes[~probes.rule.str.startswith("all")]
    assert (per_rule[["correct", "near_correct", "source_retrieval", "other_task_retrieval", "collapse"]]
            .sum(axis=1) == per_rule.n).all()
    ext = pd.read_csv(r / "tables/external_policies.csv")   # smoke.yaml runs the oracle through the BYO interface
    assert set(ext.policy) == {"oracle"} and len(ext) == 4 * 6 and (ext.n == 1).all()
    oracle = pd.read_csv(r / "tables/oracle_check.csv")
    assert len(oracle) == 24 and (oracle.rate >= 0.9).all()
    pairs = pd.read_csv(r / "counterparts/pair_index.csv")
    with h5py.File(r / "counterparts/spatial/spatial_00.hdf5", "r") as f:
        assert len(f["data"]) == len(pairs[pairs.task == "spatial_00"])
    # the fixed-budget layout study and the CALVIN analog are part of `all`
    for p in ["tables/layout_study.csv", "tables/layout_study.md", "tables/layout_study.tex",
              "tables/layout_probe.csv", "tables/layout_probe.md", "figures/layout_study.png",
              "layout_study/oracle.csv"]:
        assert (r / p).is_file(), p
    ls_models = sorted(p.parent.parent.name for p in (r / "layout_study/models").rglob("policy.pt"))
    from ectlab.layout_study.budgets import model_names
    assert ls_models == sorted(model_names(True, True))
    ls_table = pd.read_csv(r / "tables/layout_study.csv")
    assert len(ls_table) > 0
    probe = pd.read_csv(r / "tables/layout_probe.csv")             # every model but the two companions
    assert sorted(set(probe.model)) == sorted(m for m in model_names(True, True) if "companion" not in m)


def test_second_dry_run_has_nothing_to_do(smoke_run):
    res = _run(smoke_run, "-n", "all", "--configfile", "config/smoke.yaml")
    assert res.returncode == 0
    assert "Nothing to be done" in res.stdout + res.stderr, res.stdout[-3000:]


def test_changed_param_reruns_only_downstream(smoke_run, tmp_path):
    cfg = tmp_path / "more_steps.yaml"
    cfg.write_text((smoke_run / "config/smoke.yaml").read_text().replace("steps: 4", "steps: 5"))
    res = _run(smoke_run, "-n", "all", "--configfile", str(cfg))
    out = res.stdout + res.stderr
    assert res.returncode == 0
    assert "rule train:" in out and "rule evaluate:" in out
    assert "rule demos:" not in out and "rule counterparts:" not in out and "rule eval_episodes:" not in out


def test_library_edit_reruns_exactly_the_jobs_that_import_it(smoke_run, tmp_path):
    """Rules carry a digest of the ectlab modules their scripts import: with the package
    copied beside the workflow (and first on PYTHONPATH), an unchanged copy plans nothing;
    editing the replay module plans the replay evaluation and the tables that read it,
    and no training, rollouts of trained models or data stages."""
    lib = tmp_path / "lib"
    shutil.copytree(REPO / "ectlab", lib / "ectlab", ignore=shutil.ignore_patterns("__pycache__"))
    env = {"PYTHONPATH": str(lib)}
    res = _run(smoke_run, "-n", "all", "--configfile", "config/smoke.yaml", env_extra=env)
    assert "Nothing to be done" in res.stdout + res.stderr, res.stdout[-3000:]
    f = lib / "ectlab" / "eval" / "replay.py"
    f.write_text(f.read_text() + "\n# an edit\n")
    res = _run(smoke_run, "-n", "all", "--configfile", "config/smoke.yaml", env_extra=env)
    out = res.stdout + res.stderr
    assert res.returncode == 0, out[-3000:]
    assert "rule evaluate_replay:" in out and "paper_table_five_cell" in out
    for rule in ("train", "evaluate", "demos", "counterparts", "eval_episodes", "labels"):
        assert f"rule {rule}:" not in out, rule


def _kill_during(cwd: Path, rule: str, delay: float = 1.5, timeout: float = 1200) -> str:
    """Start ``snakemake -j2 all`` on the smoke config, wait until it launches a job of
    ``rule``, let that job run ``delay`` seconds, then SIGKILL the whole process group
    (Snakemake and every job).  Returns the log up to the kill."""
    env = dict(os.environ)
    env.pop("MUJOCO_GL", None)
    proc = subprocess.Popen([SNAKEMAKE, "-j2", "all", "--configfile", "config/smoke.yaml"], cwd=cwd, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True)
    lines, t0 = [], time.time()
    try:
        for line in proc.stdout:
            lines.append(line)
            if line.strip() == f"rule {rule}:" or line.strip().startswith(f"localrule {rule}:"):
                time.sleep(delay)
                break
            assert time.time() - t0 < timeout, f"no {rule} job started"
        else:
            raise AssertionError(f"the run ended before a {rule} job started:\n{''.join(lines)[-3000:]}")
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    return "".join(lines)


def test_kill9_during_counterparts_training_and_evaluation_is_survived(smoke_run, tmp_path):
    """kill -9 of Snakemake and all its jobs during counterpart replay, then during
    training, then during evaluation; after `snakemake --unlock` a plain rerun of
    `snakemake -j2 all` (the workflow profile reruns incomplete jobs) finishes the run, and
    every table is byte-identical to the uninterrupted smoke run's."""
    d = _copy_workflow(tmp_path / "killed")
    for rule in ("counterparts", "train", "evaluate"):
        _kill_during(d, rule)
        assert _run(d, "--unlock", "--configfile", "config/smoke.yaml").returncode == 0
        plan = _run(d, "-n", "all", "--configfile", "config/smoke.yaml")
        out = plan.stdout + plan.stderr
        assert plan.returncode == 0, out[-3000:]
        assert f"rule {rule}:" in out, f"the kill during {rule} left no {rule} work to redo"
    res = _run(d, "-j2", "all", "--configfile", "config/smoke.yaml")
    assert res.returncode == 0, (res.stdout + res.stderr)[-4000:]
    ref = sorted(p.relative_to(smoke_run) for p in (smoke_run / "results/tables").rglob("*") if p.is_file())
    got = sorted(p.relative_to(d) for p in (d / "results/tables").rglob("*") if p.is_file())
    assert got == ref
    differ = [str(p) for p in ref if (d / p).read_bytes() != (smoke_run / p).read_bytes()]
    assert not differ, differ
