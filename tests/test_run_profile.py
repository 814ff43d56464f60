"""ectlab.run.profile, ectlab.run.runlog / bench/run_profile.py on a synthetic Snakemake log and benchmark
files: stage sums, utilisation per time bin, the critical path, failed and unfinished jobs,
and the benchmark-path -> rule table against the workflow's own `benchmark:` directives."""
from __future__ import annotations

import glob
import os
import re
from datetime import datetime, timedelta

import pytest

from ectlab.run import profile as RP
from ectlab.run import runlog as RL

T0 = datetime(2026, 12, 17, 6, 0, 0)
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def stamp(sec: float) -> str:
    return (T0 + timedelta(seconds=sec)).strftime("[%a %b %d %H:%M:%S %Y]")


def rule_block(sec, rule, jobid, inputs=(), outputs=(), benchmark=None, wildcards=None,
               threads=None, local=True):
    lines = [stamp(sec), f"{'local' if local else ''}rule {rule}:"]
    if inputs:
        lines.append("    input: " + ", ".join(inputs))
    if outputs:
        lines.append("    output: " + ", ".join(outputs))
    lines.append(f"    log: results/logs/{rule}_{jobid}.log")
    lines.append(f"    jobid: {jobid}")
    if benchmark:
        lines.append(f"    benchmark: {benchmark}")
    lines.append("    reason: Missing output files: " + ", ".join(outputs))
    if wildcards:
        lines.append(f"    wildcards: {wildcards}")
    if threads:
        lines.append(f"    threads: {threads}")
    lines.append("    resources: tmpdir=/tmp")
    return lines


def finished(sec, rule, jobid, n, total):
    return [stamp(sec), f"Finished jobid: {jobid} (Rule: {rule})",
            f"{n} of {total} steps ({100 * n // total}%) done"]


def write_log(tmp_path, events, cores=2, total=5):
    head = ["Assuming unrestricted shared filesystem usage.", "", "Building DAG of jobs...",
            "Using shell: /usr/bin/bash", f"Provided cores: {cores}",
            "Rules claiming more threads will be scaled down.", "Job stats:",
            "job      count", "-----  -------", f"total        {total}", "",
            "Select jobs to execute...", "Execute 2 jobs..."]
    body = []
    for ev in events:
        body += ev
    logdir = tmp_path / ".snakemake" / "log"
    logdir.mkdir(parents=True, exist_ok=True)
    p = logdir / "2026-12-17T060000.000000.snakemake.log"
    p.write_text("\n".join(head + body + ["Complete log(s): x"]) + "\n")
    return str(p)


def write_bench(tmp_path, rel, s, cpu):
    p = tmp_path / rel
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text("s\th:m:s\tmax_rss\tmax_vms\tmax_uss\tmax_pss\tio_in\tio_out\tmean_load\tcpu_time\n"
                 f"{s}\t0:00:00\t100.0\t200.0\t50.0\t60.0\t0.00\t0.00\t90.0\t{cpu}\n")


B_A = "results/benchmarks/demos/goal/goal_00.tsv"
B_B = "results/benchmarks/counterparts/goal/goal_00.tsv"
B_C = "results/benchmarks/train/prefix_standard_s100_seed0.tsv"


@pytest.fixture
def chain_run(tmp_path):
    """A (0-60 s) -> B (60-180 s) -> C (180-480 s), and D (0-200 s) independent of them."""
    events = [
        rule_block(0, "demos", 1, outputs=["results/demos/goal/goal_00.hdf5"], benchmark=B_A,
                   wildcards="suite=goal, task=goal_00"),
        rule_block(0, "eval_episodes", 4, outputs=["results/episodes/goal/id.hdf5"]),
        finished(60, "demos", 1, 1, 4),
        rule_block(60, "counterparts", 2, inputs=["results/demos/goal/goal_00.hdf5"],
                   outputs=["results/counterparts/goal/goal_00.hdf5",
                            "results/counterparts/goal/goal_00_pairs.csv"], benchmark=B_B),
        finished(180, "counterparts", 2, 2, 4),
        rule_block(180, "train", 3, inputs=["results/demos/goal/goal_00.hdf5",
                                            "results/counterparts/goal/goal_00_pairs.csv"],
                   outputs=["results/models/prefix/standard/s100/seed0/policy.pt"],
                   benchmark=B_C, local=False),
        finished(200, "eval_episodes", 4, 3, 4),
        finished(480, "train", 3, 4, 4),
    ]
    log = write_log(tmp_path, events, total=4)
    write_bench(tmp_path, B_A, 58.5, 30.0)
    write_bench(tmp_path, B_B, 119.0, 90.0)
    write_bench(tmp_path, B_C, 299.0, 600.0)  # two threads' worth
    return tmp_path, log


def test_parse_log_reads_jobs_times_files_and_cores(chain_run):
    _, log = chain_run
    run = RL.parse_log(log)
    assert run.cores == 2
    assert sorted(run.jobs) == [1, 2, 3, 4]
    a, b, c, d = (run.jobs[i] for i in (1, 2, 3, 4))
    assert (a.rule, b.rule, c.rule, d.rule) == ("demos", "counterparts", "train", "eval_episodes")
    assert [j.wall_s for j in (a, b, c, d)] == [60.0, 120.0, 300.0, 200.0]
    assert all(j.status == "finished" for j in (a, b, c, d))
    assert b.outputs == ["results/counterparts/goal/goal_00.hdf5",
                         "results/counterparts/goal/goal_00_pairs.csv"]
    assert a.benchmark == B_A and d.benchmark is None
    assert a.wildcards == "suite=goal, task=goal_00"
    assert RP.dependencies(run) == {1: set(), 2: {1}, 3: {1, 2}, 4: set()}


def test_critical_path_is_the_dependent_chain(chain_run):
    _, log = chain_run
    total, chain = RP.critical_path(RL.parse_log(log))
    assert [j.jobid for j in chain] == [1, 2, 3]
    assert total == 480.0  # 60 + 120 + 300 s, longer than D (200 s) on its own


def test_two_overlapping_minute_jobs_fill_two_cores(tmp_path):
    events = [
        rule_block(0, "demos", 1, outputs=["a"], benchmark=B_A),
        rule_block(0, "counterparts", 2, outputs=["b"], benchmark=B_B),
        finished(60, "demos", 1, 1, 3),
        finished(60, "counterparts", 2, 2, 3),
        rule_block(60, "pair_index", 3, inputs=["a", "b"], outputs=["c"]),
        finished(90, "pair_index", 3, 3, 3),
        [stamp(120), "Complete log(s)"],
    ]
    log = write_log(tmp_path, events, total=3)
    write_bench(tmp_path, B_A, 59.0, 60.0)
    write_bench(tmp_path, B_B, 59.0, 30.0)
    run = RL.parse_log(log)
    bench = RL.read_benchmarks(str(tmp_path))
    bins, overall = RP.utilisation(run, bin_s=60, bench=bench)
    assert [b.start_s for b in bins] == [0.0, 60.0]
    assert bins[0].slots == pytest.approx(1.0)  # two 60 s jobs on 2 cores: 100%
    assert bins[0].cpu == pytest.approx((60 + 30) / 120)
    assert bins[1].slots == pytest.approx(30 / 120)  # one core for 30 s of the minute
    assert bins[1].cpu is None  # pair_index has no benchmark
    assert overall.slots == pytest.approx((60 + 60 + 30) / 240)
    # on 4 cores the same jobs fill half of them
    bins4, _ = RP.utilisation(run, cores=4, bin_s=60)
    assert bins4[0].slots == pytest.approx(0.5)
    total, chain = RP.critical_path(run)
    assert total == 90.0 and [j.jobid for j in chain] in ([1, 3], [2, 3])


def test_threads_occupy_slots_and_window(tmp_path):
    events = [
        rule_block(0, "train", 1, outputs=["m1"], threads=2),
        finished(100, "train", 1, 1, 2),
        rule_block(100, "labels", 2, outputs=["x"]),
        finished(200, "labels", 2, 2, 2),
    ]
    run = RL.parse_log(write_log(tmp_path, events, total=2))
    assert run.jobs[1].threads == 2
    bins, overall = RP.utilisation(run, bin_s=100)
    assert [b.slots for b in bins] == [pytest.approx(1.0), pytest.approx(0.5)]
    assert overall.slots == pytest.approx(0.75)
    assert RP.training_window(run) == (0.0, 100.0)
    _, win = RP.utilisation(run, bin_s=100, window=RP.training_window(run))
    assert win.slots == pytest.approx(1.0)


def test_failed_and_unfinished_jobs(tmp_path):
    events = [
        rule_block(0, "demos", 1, outputs=["a"]),
        rule_block(0, "train", 2, outputs=["m"]),
        [stamp(30), "Error in rule demos:", "    message: None", "    jobid: 1",
         "    output: a"],
        [stamp(90), "Will exit after finishing currently running jobs (scheduler)."],
    ]
    run = RL.parse_log(write_log(tmp_path, events, total=2))
    assert run.jobs[1].status == "failed" and run.jobs[1].wall_s == 30.0
    assert run.jobs[2].status == "running" and run.jobs[2].end is None
    bins, overall = RP.utilisation(run, bin_s=90)
    # demos 30 s + train up to the log's last stamp (90 s), on 2 cores over 90 s
    assert overall.slots == pytest.approx((30 + 90) / 180)
    # only finished jobs enter the stage table
    rows = RP.stage_table(RP.records_from_log(run, {}))
    assert sum(r.jobs for r in rows.values()) == 0


def test_stage_tables_from_benchmarks_and_log(chain_run):
    tmp_path, log = chain_run
    bench = RL.read_benchmarks(str(tmp_path))
    assert set(bench) == {B_A, B_B, B_C}
    rows = RP.stage_table(RP.records_from_benchmarks(bench))
    assert rows["data"].jobs == 2
    assert rows["data"].wall_s == pytest.approx(58.5 + 119.0)
    assert rows["data"].cpu_s == pytest.approx(120.0)
    assert rows["training"].jobs == 1 and rows["training"].cpu_s == pytest.approx(600.0)
    # the log adds eval_episodes (no benchmark): its wall from the log, no CPU
    rows = RP.stage_table(RP.records_from_log(RL.parse_log(log), bench))
    assert rows["data"].jobs == 3 and rows["data"].no_cpu == 1
    assert rows["data"].wall_s == pytest.approx(58.5 + 119.0 + 200.0)
    assert rows["training"].wall_s == pytest.approx(299.0)


def test_stage_of_rules():
    assert RP.stage_of("train") == RP.stage_of("layout_train") == RP.stage_of("mech_train") == "training"
    for r in ("evaluate", "evaluate_replay", "evaluate_external", "layout_evaluate", "mech_evaluate"):
        assert RP.stage_of(r) == "evaluation", r
    for r in ("stress_eval", "stress_episodes", "probe_eval", "probe_table"):
        assert RP.stage_of(r) == "probes", r
    for r in ("demos", "counterparts", "pair_index", "eval_episodes", "oracle_suite", "layout_demos"):
        assert RP.stage_of(r) == "data", r
    for r in ("labels", "label_table", "five_cell_table", "provenance", "all"):
        assert RP.stage_of(r) == "reports", r


def test_benchmark_rules_match_the_workflow():
    """Every `benchmark:` directive of the workflow maps back to its own rule."""
    seen = 0
    for smk in glob.glob(os.path.join(ROOT, "workflow", "rules", "*.smk")):
        text = open(smk).read()
        # a rule's body: its indented lines (up to the next unindented line: a rule, a loop, a def)
        for m in re.finditer(r"^rule (\w+):(.*?)(?=^\S|\Z)", text, re.S | re.M):
            rule, body = m.group(1), m.group(2)
            b = re.search(r"benchmark:\s*\n\s*f?\"results/benchmarks/([^\"]+)\"", body)
            if not b:
                continue
            path = re.sub(r"\{+(\w+)\}+", lambda w: {"arch": "prefix"}.get(w.group(1), "x"),
                          b.group(1))
            assert RP.rule_for_benchmark(path) == rule, (rule, path)
            seen += 1
    assert seen >= 20


def test_cli_report(chain_run, capsys):
    import importlib.util

    tmp_path, log = chain_run
    spec = importlib.util.spec_from_file_location("run_profile_cli",
                                                  os.path.join(ROOT, "bench", "run_profile.py"))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    mod.main(["--root", str(tmp_path), "--bin-min", "1"])
    out = capsys.readouterr().out
    assert "| training | 1 | 5.0 | 10.0 | 2.01 | 0 |" in out
    assert "Critical path: 8.0 min over 3 jobs" in out
    assert "train" in out.split("Critical path")[1]
    # 480 s run on 2 cores: 60+120+300+200 = 680 slot-s of 960
    assert "job slots 71% of 2 cores" in out
