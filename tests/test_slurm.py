"""profiles/slurm under a real SLURM: a one-node cluster started by the test
(tests/slurm_cluster.py: Debian's slurm-wlm and munge, everything in a temporary
directory) runs the smoke config's jobs for one model's training and one evaluation
through snakemake-executor-plugin-slurm, each job a SLURM job.

Opt-in: it runs only with ECTLAB_SLURM=1 (CI has no SLURM, and the run takes many
minutes: every job starts Snakemake twice inside SLURM). Once asked for, a missing
SLURM, munge or plugin is a failure, not a skip. docs/reproducibility.md ("The SLURM
profile on a one-node cluster") has the set-up and the command.

The profile run is profiles/slurm/config.yaml itself with the fewest changes this
cluster needs (TEST_OVERRIDES below): the account, and the plugin's status query by
squeue (there is no accounting database, so sacct cannot answer). Partitions (cpu, gpu)
and the GPU request (gres gpu:1; the node declares one GPU with /dev/null for its device
file, so no GPU is there) are the real profile's.
"""
from __future__ import annotations

import copy
import os
import shutil
import signal
import subprocess
import time
from pathlib import Path

import pytest
from conftest import find_snakemake

REPO = Path(__file__).resolve().parents[1]
OPT_IN = "ECTLAB_SLURM"

pytestmark = [pytest.mark.slow, pytest.mark.skipif(
    os.environ.get(OPT_IN, "") != "1",
    reason=f"opt-in: set {OPT_IN}=1 to run profiles/slurm on a one-node SLURM cluster "
           "(needs slurm-wlm, munge and snakemake-executor-plugin-slurm; docs/reproducibility.md)")]

# The smallest target with a `train` and an `evaluate` job: one model's records on one
# suite (its DAG: demos, counterparts, stored episodes, embeddings, subsets, pair index).
MODEL = "prefix/standard/s100/seed0"
TARGET = f"results/eval/{MODEL}/spatial.parquet"
ACCOUNT = "ectlab_test"
# What the test profile changes in profiles/slurm/config.yaml, and nothing else.
TEST_OVERRIDES = {
    ("default-resources", "slurm_account"): ACCOUNT,      # the real one says CHANGE_ME
    ("slurm-status-command",): "squeue",                   # no slurmdbd here: sacct cannot answer
    ("slurm-init-seconds-before-status-checks",): 5,       # first status query after 5 s, not 40
    ("slurm-keep-successful-logs",): True,                 # keep every job's SLURM log to read
}
GPU_RULES = ("train", "mech_train", "layout_train", "rl_train")
RUN_TIMEOUT = 3600


def _snakemake_python(exe: str) -> str:
    """The interpreter a snakemake script runs with (its shebang)."""
    first = Path(exe).read_text(errors="replace").splitlines()[0]
    return first[2:].strip().split()[0] if first.startswith("#!") else exe


def _require_tools() -> str:
    """The snakemake to use; fails (the test was asked for) when SLURM, munge or the plugin
    is missing."""
    from slurm_cluster import missing_programs

    missing = missing_programs()
    if missing:
        pytest.fail(f"{OPT_IN}=1 but {', '.join(missing)} not found: apt-get install slurm-wlm munge",
                    pytrace=False)
    exe = find_snakemake()
    if exe is None:
        pytest.fail(f"{OPT_IN}=1 but no snakemake (ECTLAB_SNAKEMAKE or next to the interpreter)", pytrace=False)
    py = _snakemake_python(exe)
    res = subprocess.run([py, "-c", "import snakemake_executor_plugin_slurm, snakemake_executor_plugin_slurm_jobstep"],
                         capture_output=True, text=True)
    if res.returncode != 0:
        pytest.fail(f"{OPT_IN}=1 but {py} (the interpreter of {exe}) lacks snakemake-executor-plugin-slurm: "
                    "pip install -c constraints.txt snakemake-executor-plugin-slurm==2.8.0 there, or point "
                    f"ECTLAB_SNAKEMAKE at a snakemake that has it (docs/reproducibility.md)\n{res.stderr[-1000:]}",
                    pytrace=False)
    return exe


def derived_profile(real: dict) -> dict:
    """The real profile with TEST_OVERRIDES applied."""
    prof = copy.deepcopy(real)
    for keys, value in TEST_OVERRIDES.items():
        d = prof
        for k in keys[:-1]:
            d = d[k]
        d[keys[-1]] = value
    return prof


def _copy_workflow(d: Path) -> Path:
    d.mkdir(parents=True, exist_ok=True)
    shutil.copy(REPO / "Snakefile", d / "Snakefile")
    for sub in ("workflow", "config", "profiles"):
        shutil.copytree(REPO / sub, d / sub)
    return d


def _job_stats(text: str) -> dict:
    """Snakemake's 'Job stats' table (rule -> count), without the total."""
    block = text.split("Job stats:", 1)[1]
    stats = {}
    for line in block.splitlines()[3:]:
        parts = line.split()
        if len(parts) != 2 or not parts[1].isdigit():
            break
        stats[parts[0]] = int(parts[1])
    stats.pop("total", None)
    return stats


def _rule_of(comment: str) -> str:
    """The rule of a job from the plugin's --comment: rule_<rule>[_wildcards_<values>]."""
    assert comment.startswith("rule_"), comment
    return comment[len("rule_"):].split("_wildcards_", 1)[0]


@pytest.fixture(scope="module")
def slurm_run(tmp_path_factory):
    import yaml
    from slurm_cluster import one_node_cluster

    exe = _require_tools()
    base = tmp_path_factory.mktemp("slurm")
    wf = _copy_workflow(base / "wf")
    real = yaml.safe_load((REPO / "profiles/slurm/config.yaml").read_text())
    prof_dir = wf / "profiles" / "slurm_test"
    prof_dir.mkdir()
    (prof_dir / "config.yaml").write_text(yaml.safe_dump(derived_profile(real), sort_keys=False))

    with one_node_cluster(base / "cluster") as cluster:
        env = dict(cluster.env, HF_HUB_OFFLINE="1")
        env.pop("MUJOCO_GL", None)       # the pipeline sets egl itself (as in test_end_to_end.py)
        args = [TARGET, "--configfile", "config/smoke.yaml"]
        plan = subprocess.run([exe, "-n", *args], cwd=wf, env=env, capture_output=True, text=True, timeout=600)
        assert plan.returncode == 0, plan.stdout[-3000:] + plan.stderr[-3000:]
        t0 = time.monotonic()
        proc = subprocess.Popen([exe, "--profile", str(prof_dir), *args], cwd=wf, env=env, text=True,
                                stdout=subprocess.PIPE, stderr=subprocess.STDOUT, start_new_session=True)
        try:
            out, _ = proc.communicate(timeout=RUN_TIMEOUT)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            out, _ = proc.communicate()
            pytest.fail(f"snakemake under SLURM ran past {RUN_TIMEOUT} s:\n{out[-4000:]}", pytrace=False)
        seconds = time.monotonic() - t0
        print(f"\nsnakemake --profile (slurm) {TARGET}: {seconds:.0f} s")
        run = {"wf": wf, "rc": proc.returncode, "out": out, "seconds": seconds,
               "plan": _job_stats(plan.stdout + plan.stderr), "jobs": cluster.jobs(),
               "completions": cluster.completions(), "real": real,
               "used": yaml.safe_load((prof_dir / "config.yaml").read_text())}
    return run                           # the cluster is down again: the tests read what it recorded


def _flatten(d: dict, prefix: tuple = ()) -> dict:
    out = {}
    for k, v in d.items():
        out.update(_flatten(v, prefix + (k,)) if isinstance(v, dict) else {prefix + (k,): v})
    return out


def test_profile_is_the_real_one_but_for_the_overrides(slurm_run):
    real, used = slurm_run["real"], slurm_run["used"]
    assert real["executor"] == "slurm" and used["executor"] == "slurm"
    r, u = _flatten(real), _flatten(used)
    changed = {k for k in set(r) | set(u) if r.get(k, "<absent>") != u.get(k, "<absent>")}
    assert changed == set(TEST_OVERRIDES), changed
    for rule in GPU_RULES:                  # the real profile's GPU rules, unchanged
        assert used["set-resources"][rule] == {"slurm_partition": "gpu", "gres": "gpu:1"}
    assert used["default-resources"]["slurm_partition"] == "cpu"


def test_run_succeeds_and_writes_the_outputs(slurm_run):
    import pandas as pd

    assert slurm_run["rc"] == 0, slurm_run["out"][-6000:]
    wf = slurm_run["wf"]
    assert (wf / "results/models" / MODEL / "policy.pt").is_file()
    rec = pd.read_parquet(wf / TARGET)
    assert sorted(rec.cell) == sorted(["id", "sem", "obj", "swap", "task", "env"])


def test_every_job_ran_as_a_slurm_job(slurm_run):
    """Each job of the plan is one finished SLURM job of this run, named by the plugin's run
    id, with the rule in its comment, on the account from the profile's default-resources."""
    jobs, plan = slurm_run["jobs"], slurm_run["plan"]
    assert "train" in plan and "evaluate" in plan, plan
    ran = {}
    for j in jobs:
        ran.setdefault(_rule_of(j["Comment"]), []).append(j)
    assert {r: len(js) for r, js in ran.items()} == plan
    assert len({j["JobName"] for j in jobs}) == 1          # the plugin's run uuid
    for j in jobs:
        assert j["JobState"] == "COMPLETED" and j["ExitCode"] == "0:0", j
        assert j["Account"] == ACCOUNT, j
    # the job completion log (written by slurmctld as each job ended) agrees
    done = {c["JobId"]: c for c in slurm_run["completions"]}
    for j in jobs:
        assert done[j["JobId"]]["JobState"] == "COMPLETED" and done[j["JobId"]]["Partition"] == j["Partition"]


def test_training_went_to_gpu_and_the_rest_to_cpu(slurm_run):
    """Partition, GPU request, time limit and memory of each job are the profile's and the
    rules' resources: train on gpu with gres gpu:1 (set-resources); evaluate on cpu with the
    profile's 240 min; a rule without runtime / mem_mb gets the profile's defaults."""
    by_rule = {}
    for j in slurm_run["jobs"]:
        by_rule.setdefault(_rule_of(j["Comment"]), []).append(j)
    for rule, js in by_rule.items():
        for j in js:
            if rule in GPU_RULES:
                assert j["Partition"] == "gpu" and "gres:gpu:1" in j.get("TresPerNode", ""), j
            else:
                assert j["Partition"] == "cpu" and "gpu" not in j.get("TresPerNode", ""), j
    (train,), (evaluate,) = by_rule["train"], by_rule["evaluate"]
    assert train["Partition"] == "gpu" and evaluate["Partition"] == "cpu"
    assert evaluate["TimeLimit"] == "04:00:00"             # set-resources evaluate: runtime 240
    assert train["TimeLimit"] == "02:00:00"                # the rule's training.runtime (120)
    assert train["MinMemoryNode"] == "1000M"               # the rule's training.mem_mb (smoke: 1000)
    (subsets,) = by_rule["data_subsets"]                   # no resources of its own
    assert subsets["TimeLimit"] == "01:00:00" and subsets["MinMemoryNode"] == "4000M"
    # the training job's SLURM log: Snakemake ran the rule inside the allocation
    logs = list((slurm_run["wf"] / ".snakemake/slurm_logs/rule_train").rglob(f"{train['JobId']}.log"))
    assert len(logs) == 1 and "rule train:" in logs[0].read_text()
