"""A small end-to-end run of the whole workflow on the smoke config, then a second dry
run that finds nothing to do (only changed stages rerun)."""
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import h5py
import pandas as pd
import pytest
from conftest import find_snakemake, require_snakemake

pytestmark = pytest.mark.slow   # the smoke run and the runs that reuse it: `-m "not slow"` leaves them out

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


def _job_blocks(log: str, rule: str) -> list[dict[str, str]]:
    """The job blocks Snakemake printed for ``rule`` (``rule <name>:`` then indented
    ``key: value`` lines): one dict per job, e.g. ``output``, ``log``, ``jobid``."""
    blocks, cur = [], None
    for line in log.splitlines():
        s = line.strip()
        if s in (f"rule {rule}:", f"localrule {rule}:"):
            cur = {}
            blocks.append(cur)
        elif cur is not None and line.startswith("    ") and ": " in s:
            k, v = s.split(": ", 1)
            cur[k] = v
        else:
            cur = None
    return blocks


def _kill_during(cwd: Path, rule: str, hold: str, ready=None, timeout: float = 1800,
                 targets: tuple[str, ...] = ("all",)) -> tuple[str, dict[str, str]]:
    """Start ``snakemake -j2 <targets>`` on the smoke config and SIGKILL the whole process group
    (Snakemake and every job) while a job of ``rule`` holds at ``hold`` (``<rule>:<point>`` of
    :func:`ectlab.run.job.fault_hold`, set in ``ECTLAB_FAULT_HOLD`` for this run only): once the
    job's log says it holds there and ``ready(job)`` (if given) is true, e.g. its checkpoint
    file exists.  Returns the log up to the kill and the killed job's block
    (:func:`_job_blocks`)."""
    env = dict(os.environ)
    env.pop("MUJOCO_GL", None)
    env["ECTLAB_FAULT_HOLD"] = hold
    proc = subprocess.Popen([SNAKEMAKE, "-j2", *targets, "--configfile", "config/smoke.yaml"], cwd=cwd, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True)
    lines: list[str] = []

    def read():
        for line in proc.stdout:
            lines.append(line)
    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    t0, job = time.time(), None
    try:
        while job is None:
            assert time.time() - t0 < timeout, f"no {rule} job reached its kill point:\n{''.join(lines)[-3000:]}"
            if proc.poll() is not None and not reader.is_alive():
                raise AssertionError(f"the run ended before a {rule} job was killed:\n{''.join(lines)[-3000:]}")
            for b in _job_blocks("".join(lines), rule):
                lp = cwd / b.get("log", "no log")
                if (lp.is_file() and "ECTLAB_FAULT_HOLD: holding at" in lp.read_text(errors="replace")
                        and (ready is None or ready(b))):
                    job = b
                    break
            time.sleep(0.2)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        reader.join(timeout=10)
    return "".join(lines), job


def _planned_outputs(cwd: Path, rule: str, targets: tuple[str, ...] = ("all",)) -> set[str]:
    """Every output path of the ``rule`` jobs a dry run of ``targets`` plans."""
    plan = _run(cwd, "-n", *targets, "--configfile", "config/smoke.yaml")
    out = plan.stdout + plan.stderr
    assert plan.returncode == 0, out[-3000:]
    return {p.strip() for b in _job_blocks(out, rule) for p in b.get("output", "").split(",") if p.strip()}


def _train_work_dir(job: dict[str, str]) -> str:
    """results/work/train/<arch>_<method>_s<scale>_seed<seed> of a train job's block."""
    wc = dict(kv.split("=", 1) for kv in job["wildcards"].split(", "))
    return f"results/work/train/{wc['arch']}_{wc['method']}_s{wc['scale']}_seed{wc['seed']}"


def _same_content(a, b) -> bool:
    import torch
    if isinstance(a, torch.Tensor):
        return isinstance(b, torch.Tensor) and a.dtype == b.dtype and a.shape == b.shape and torch.equal(a, b)
    if isinstance(a, dict):
        return isinstance(b, dict) and list(a) == list(b) and all(_same_content(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)):
        return type(a) is type(b) and len(a) == len(b) and all(_same_content(x, y) for x, y in zip(a, b))
    return type(a) is type(b) and a == b


def _same_output(a: Path, b: Path) -> bool:
    """Byte-identical files; a torch checkpoint (``.pt``) compares by content instead: every
    key in order, every tensor (dtype, shape, values) and value equal.  Its bytes are not
    reproducible across a resume: the pickle memoises strings by object identity (a key read
    back from the checkpoint is another object than the config's), and the archive's
    ``.data/serialization_id`` is derived from the records' checksums (measured: a resumed
    and an uninterrupted smoke training job differ in these two records, nothing else)."""
    if a.suffix == ".pt":
        import torch
        return _same_content(torch.load(a, map_location="cpu", weights_only=True),
                             torch.load(b, map_location="cpu", weights_only=True))
    return a.read_bytes() == b.read_bytes()


def _smoke_job(run: Path, rule: str, **wildcards: str) -> dict[str, str]:
    """The block (:func:`_job_blocks`) of the ``rule`` job the finished run ``run`` ran
    first among those whose wildcards include ``wildcards``, from its Snakemake logs."""
    for lp in sorted((run / ".snakemake" / "log").glob("*.snakemake.log")):
        for b in _job_blocks(lp.read_text(), rule):
            wc = dict(kv.split("=", 1) for kv in b.get("wildcards", "").split(", ") if "=" in kv)
            if "output" in b and all(wc.get(k) == v for k, v in wildcards.items()):
                return b
    raise AssertionError(f"the smoke run ran no {rule} job with {wildcards}")


def test_kill9_during_counterparts_training_and_evaluation_is_survived(smoke_run, tmp_path):
    """kill -9 of Snakemake and all its jobs, in a copy of the finished smoke run (results
    and Snakemake's metadata, modification times kept) in which one job is undone at a time
    (its outputs, log and, for training, its work directory removed) and run on its own:
    a counterpart construction once it has replayed its first counterpart, the prefix
    ECT-loss training job once it has written its first checkpoint (update 2 of 4), and an
    evaluation once it has rolled out its first episode (each job holds there,
    ECTLAB_FAULT_HOLD).  After each kill and `snakemake --unlock`: the killed job itself is
    planned again by a dry run of its outputs (not taken as done; a dry run of ``all`` would
    not plan it, since the copy already holds everything downstream of it); a killed
    counterparts or evaluation job left no outputs; the
    killed job, rerun on its own, resumes where it can (training: from its checkpoint, as
    its log says) and writes outputs byte-identical to the uninterrupted smoke run's (a
    checkpoint: identical content, :func:`_same_output`).  A plain `snakemake -j2 all` then
    finishes the run and every table is byte-identical to the smoke run's."""
    import torch
    d = tmp_path / "killed"
    shutil.copytree(smoke_run, d, symlinks=True, ignore=shutil.ignore_patterns("locks"))
    plan = _run(d, "-n", "all", "--configfile", "config/smoke.yaml")
    assert "Nothing to be done" in plan.stdout + plan.stderr, (plan.stdout + plan.stderr)[-3000:]
    for rule, hold, ready, wildcards in (
            ("counterparts", "counterparts:counterparts_replay", None, {}),
            ("train", "train:train_checkpoint", lambda job: (d / _train_work_dir(job) / "policy.pt").is_file(),
             {"arch": "prefix", "method": "ect_loss"}),
            ("evaluate", "evaluate:evaluate_episode", None, {"arch": "prefix", "method": "standard", "scale": "100"})):
        undone = _smoke_job(smoke_run, rule, **wildcards)
        outputs = [p.strip() for p in undone["output"].split(",")]
        for p in [*outputs, undone.get("log", "")]:
            if p and (d / p).is_file():
                (d / p).unlink()
        if rule == "train":
            shutil.rmtree(d / _train_work_dir(undone))
        _, job = _kill_during(d, rule, hold=hold, ready=ready, targets=tuple(outputs))
        assert job["output"] == undone["output"], (job, undone)
        if rule == "train":
            ckpt = torch.load(d / _train_work_dir(job) / "policy.pt", map_location="cpu", weights_only=True)
            assert ckpt["step"] == 2, ckpt["step"]            # smoke: 4 updates, a checkpoint every 2
        if rule in ("counterparts", "evaluate"):
            assert not any((d / p).exists() for p in outputs), f"a killed {rule} job left outputs"
        if rule == "evaluate":
            assert not list((d / Path(outputs[0]).parent).glob("*.partial")), "a killed evaluation left a partial file"
        assert _run(d, "--unlock", "--configfile", "config/smoke.yaml").returncode == 0
        planned = _planned_outputs(d, rule, tuple(outputs))
        assert set(outputs) <= planned, f"the killed {rule} job is not planned again: {outputs} vs {sorted(planned)}"
        res = _run(d, "-j2", *outputs, "--configfile", "config/smoke.yaml")     # the killed job, on its own
        assert res.returncode == 0, (res.stdout + res.stderr)[-4000:]
        if rule == "train":
            log = (d / job["log"]).read_text()
            assert f"{_train_work_dir(job)}/policy.pt: resumed from update 2 of 4" in log, log[-3000:]
            assert "ECTLAB_FAULT_HOLD" not in log and "training from scratch" not in log, log[-3000:]
        differ = [p for p in outputs if not _same_output(d / p, smoke_run / p)]
        assert not differ, f"the rerun killed {rule} job's outputs differ from the uninterrupted run's: {differ}"
    res = _run(d, "-j2", "all", "--configfile", "config/smoke.yaml")
    assert res.returncode == 0, (res.stdout + res.stderr)[-4000:]
    ref = sorted(p.relative_to(smoke_run) for p in (smoke_run / "results/tables").rglob("*") if p.is_file())
    got = sorted(p.relative_to(d) for p in (d / "results/tables").rglob("*") if p.is_file())
    assert got == ref
    differ = [str(p) for p in ref if (d / p).read_bytes() != (smoke_run / p).read_bytes()]
    assert not differ, differ


def test_rl_target_runs_on_the_smoke_models(smoke_run):
    """`snakemake rl` (issue 23): PPO on the smoke run's models, the paired start curves, the
    RL models on every cell, tab. pirl, the paired training-time table and the curves."""
    res = _run(smoke_run, "-j2", "rl", "--configfile", "config/smoke.yaml")
    assert res.returncode == 0, res.stdout[-4000:] + res.stderr[-4000:]
    r = smoke_run / "results"
    arms = ("standard", "ect_data", "ect_loss")
    for m in arms:
        d = r / "rl/models/prefix" / m / "s100/seed0"
        rl = pd.read_csv(d / "curve.csv", dtype={"outcomes": str})
        st = pd.read_csv(d / "start_curve.csv", dtype={"outcomes": str})
        assert list(rl["update"]) == list(st["update"]) == [0, 1, 2]      # two updates and the final rollout
        o_rl, o_st = rl["outcomes"].tolist(), st["outcomes"].tolist()
        assert o_rl[0] == o_st[0] and len(o_st[0]) == 2                     # update 0: the same rollout
        for suite in ("spatial", "object", "goal", "long"):
            assert (r / "rl/eval/prefix" / m / "s100/seed0" / f"{suite}.parquet").exists()
    t = pd.read_csv(r / "tables/rl_training.csv")
    assert sorted(t["method"]) == sorted(arms) and (t["n"] == 4).all() and (t["from_update"] == 1).all()
    pirl = pd.read_csv(r / "tables/pirl.csv")
    assert set(pirl["stage"]) == {"imitation", "rl"}
    assert (r / "figures/rl_curves.png").stat().st_size > 0
    res = _run(smoke_run, "-n", "rl", "--configfile", "config/smoke.yaml")
    assert res.returncode == 0 and "Nothing to be done" in res.stdout + res.stderr, res.stdout[-3000:]
