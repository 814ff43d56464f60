"""Measured profile of a Snakemake run: where the time went, how busy the cores were, and
which chain of jobs set the wall time.

Two sources, both written by Snakemake itself:

* the benchmark files ``results/benchmarks/**/*.tsv`` (one row per run of a job, columns
  ``s`` = wall seconds and ``cpu_time`` = CPU seconds of the job's process tree, among
  others) give each benchmarked job's wall and CPU time;
* the run log ``.snakemake/log/*.snakemake.log`` gives every job's rule, ``jobid``,
  ``input:``/``output:`` files and ``threads:``, its start (the ``[Thu Dec 17 06:17:35
  2026]`` stamp above its ``rule NAME:`` block) and its end (the stamp above ``Finished
  jobid: N (Rule: NAME)``, or above ``Error in rule NAME:``), and the cores (``Provided
  cores: N``).

From them: CPU-minutes and wall-job-minutes per stage (:func:`stage_of`), the cores'
utilisation over the run (busy job slots / cores, and benchmarked CPU / cores, per time
bin), and the critical path (the longest chain of dependent jobs by wall time; a job
depends on every job of the same log that wrote one of its inputs).

Reading the two sources is :mod:`ectlab.run.runlog`; ``bench/run_profile.py`` is the
command line; everything here is importable and tested
(``tests/test_run_profile.py``).  Nothing is written next to the results.
"""
from __future__ import annotations

import glob
import os
import re
from dataclasses import dataclass
from datetime import datetime

from .runlog import Bench, Job, RunLog, parse_log, read_benchmarks

# ----------------------------------------------------------------------------- stages
STAGES = ("data", "training", "evaluation", "probes", "reports")
STAGE_LABELS = {
    "data": "demos, counterparts, episodes, oracle, embeddings, subsets (stages 1-2)",
    "training": "train, layout_train, mech_train",
    "evaluation": "evaluate*, *_evaluate rollouts, rl_start_curve",
    "probes": "stress_*, probe_*, mech readout/patching/injection",
    "reports": "labels, tables, figures, everything else",
}
TRAINING_RULES = frozenset({"train", "layout_train", "mech_train", "rl_train"})
PROBE_RULES = frozenset({"mech_readout", "mech_patching", "mech_injection"})
DATA_RULES = frozenset({
    "demos", "counterparts", "pair_index", "data_subsets", "natural_pairs",
    "embed_instructions", "embed_probe_instructions", "eval_episodes", "oracle_suite",
    "layout_demos", "layout_selections", "layout_natural_pairs", "layout_counterparts",
    "layout_constructed_pairs", "layout_episodes", "layout_oracle", "layout_embeddings",
    "mech_episodes", "mech_embeddings", "mech_subsets",
})


def stage_of(rule: str) -> str:
    """The stage a rule's jobs are counted under (one of :data:`STAGES`)."""
    if rule in TRAINING_RULES:
        return "training"
    if rule.startswith("evaluate") or rule.endswith("_evaluate") or rule == "rl_start_curve":
        return "evaluation"
    if rule.startswith(("stress_", "probe_")) or rule in PROBE_RULES:
        return "probes"
    if rule in DATA_RULES:
        return "data"
    return "reports"


# Benchmark path pattern (relative to results/benchmarks/; matched from the start with
# re.match) -> the rule that writes it, first match wins.  Used for benchmark files no given log names (e.g. jobs of earlier invocations);
# tests/test_run_profile.py checks it against every `benchmark:` directive of the workflow.
BENCHMARK_RULES = (
    ("demos/", "demos"),
    ("counterparts/", "counterparts"),
    ("object_counterparts/", "object_counterparts"),
    ("eval_episodes/[^/]*_posgen_", "posgen_episodes"),
    ("eval_episodes/", "eval_episodes"),
    ("posgen/", "posgen_eval"),
    ("oracle/", "oracle_suite"),
    ("embed_instructions.tsv", "embed_instructions"),
    ("train/", "train"),
    ("eval/replay_", "evaluate_replay"),
    ("eval/external_", "evaluate_external"),
    ("eval/", "evaluate"),
    ("labels/", "labels"),
    ("stress/", "stress_eval"),
    ("probes/", "probe_eval"),
    ("layout_study/demos/", "layout_demos"),
    ("layout_study/counterparts/", "layout_counterparts"),
    ("layout_study/train/", "layout_train"),
    ("layout_study/eval/", "layout_evaluate"),
    ("mech/train_", "mech_train"),
    ("mech/eval_", "mech_evaluate"),
    ("mech/readout_", "mech_readout"),
    ("mech/patching_", "mech_patching"),
    ("mech/injection_", "mech_injection"),
    ("rl/train_", "rl_train"),
    ("rl/eval_", "rl_evaluate"),
    ("rl/start_curve_", "rl_start_curve"),
)


def rule_for_benchmark(relpath: str) -> str:
    """The rule that writes benchmark file `relpath` (relative to results/benchmarks/)."""
    relpath = relpath.replace(os.sep, "/")
    for pattern, rule in BENCHMARK_RULES:
        if re.match(pattern, relpath):
            return rule
    return "unknown"


def _job_end(job: Job, run: RunLog) -> datetime:
    """A job's end; a job still running when the log stops counts up to the log's last stamp."""
    return job.end if job.end is not None else run.last


# ----------------------------------------------------------------------------- stage table
@dataclass
class StageRow:
    stage: str
    jobs: int = 0
    wall_s: float = 0.0
    cpu_s: float = 0.0
    no_cpu: int = 0  # jobs without a benchmark CPU time (wall from the log, CPU not counted)

    @property
    def cpu_per_wall(self) -> float:
        return self.cpu_s / self.wall_s if self.wall_s else float("nan")


def records_from_benchmarks(bench: dict[str, Bench]) -> list[tuple[str, float, float | None]]:
    """(rule, wall s, CPU s) of every benchmark file."""
    out = []
    for rel, b in bench.items():
        sub = rel.split("results/benchmarks/", 1)[-1]
        out.append((rule_for_benchmark(sub), b.s, b.cpu_s))
    return out


def records_from_log(run: RunLog, bench: dict[str, Bench]) -> list[tuple[str, float, float | None]]:
    """(rule, wall s, CPU s) of every finished job of `run`: the benchmark's numbers where the
    job has one, else the log's start-to-finish wall time and no CPU time."""
    out = []
    for job in run.jobs.values():
        if job.status != "finished" or job.wall_s is None:
            continue
        b = bench.get(job.benchmark) if job.benchmark else None
        if b is not None:
            out.append((job.rule, b.s, b.cpu_s))
        else:
            out.append((job.rule, job.wall_s, None))
    return out


def stage_table(records) -> dict[str, StageRow]:
    rows = {s: StageRow(s) for s in STAGES}
    for rule, wall, cpu in records:
        r = rows[stage_of(rule)]
        r.jobs += 1
        r.wall_s += wall
        if cpu is None:
            r.no_cpu += 1
        else:
            r.cpu_s += cpu
    return rows


# ----------------------------------------------------------------------------- utilisation
@dataclass
class Bin:
    start_s: float  # seconds from the run's start
    length_s: float
    slots: float  # busy job slots / cores over the bin (0..1)
    cpu: float | None  # benchmarked CPU seconds / (cores x bin length); None without benchmarks


def _overlap(a0, a1, b0, b1) -> float:
    return max(0.0, min(a1, b1) - max(a0, b0))


def _intervals(run: RunLog, bench: dict[str, Bench] | None):
    """(start s, end s, slots, CPU s or None) per timed job, from the run's first stamp."""
    t0 = run.first
    out = []
    for job in run.timed_jobs:
        a = (job.start - t0).total_seconds()
        b = (_job_end(job, run) - t0).total_seconds()
        b_ = bench.get(job.benchmark) if (bench and job.benchmark) else None
        out.append((a, b, job.threads, b_.cpu_s if b_ is not None else None))
    return out


def utilisation(run: RunLog, cores: int | None = None, bin_s: float = 300.0,
                bench: dict[str, Bench] | None = None,
                window: tuple[float, float] | None = None) -> tuple[list[Bin], Bin]:
    """Per-bin and overall utilisation of `cores` (default: the log's) over the run.

    A job occupies min(threads, cores) slots from its start to its end; its benchmarked CPU
    time is spread evenly over that interval.  `window` (seconds from the run's first stamp)
    restricts the span; by default it is the whole log."""
    cores = cores or run.cores or 1
    iv = _intervals(run, bench)
    if not iv:
        return [], Bin(0.0, 0.0, 0.0, None)
    lo, hi = window if window is not None else (0.0, (run.last - run.first).total_seconds())
    if hi <= lo:
        hi = lo + 1e-9

    def measure(b0, b1):
        busy = cpu = 0.0
        have_cpu = False
        for a, b, thr, c in iv:
            ov = _overlap(a, b, b0, b1)
            if ov <= 0:
                continue
            busy += ov * min(thr, cores)
            if c is not None:
                have_cpu = True
                cpu += c * (ov / (b - a)) if b > a else c
        span = (b1 - b0) * cores
        return Bin(b0 - lo, b1 - b0, busy / span, cpu / span if have_cpu else None)

    bins = []
    t = lo
    while t < hi - 1e-9:
        bins.append(measure(t, min(t + bin_s, hi)))
        t += bin_s
    return bins, measure(lo, hi)


def training_window(run: RunLog) -> tuple[float, float] | None:
    """(first training start, last training end) in seconds from the run's first stamp."""
    tr = [j for j in run.timed_jobs if j.rule in TRAINING_RULES]
    if not tr:
        return None
    t0 = run.first
    return (min((j.start - t0).total_seconds() for j in tr),
            max((_job_end(j, run) - t0).total_seconds() for j in tr))


# ----------------------------------------------------------------------------- critical path
def dependencies(run: RunLog) -> dict[int, set[int]]:
    """jobid -> the jobids (same log) that wrote one of its inputs."""
    producer = {}
    for job in run.jobs.values():
        for f in job.outputs:
            producer[os.path.normpath(f)] = job.jobid
    deps = {}
    for job in run.jobs.values():
        deps[job.jobid] = {producer[k] for k in (os.path.normpath(f) for f in job.inputs)
                           if k in producer and producer[k] != job.jobid}
    return deps


def _order(jobs: dict[int, Job], deps: dict[int, set[int]]) -> list[int]:
    """Topological order of `jobs` (dependencies first)."""
    order, state = [], {}
    for root in sorted(jobs):
        if root in state:
            continue
        stack = [(root, iter(sorted(deps.get(root, ()))))]
        state[root] = 1
        while stack:
            node, it = stack[-1]
            nxt = next((d for d in it if d in jobs and state.get(d) is None), None)
            if nxt is None:
                stack.pop()
                state[node] = 2
                order.append(node)
            else:
                state[nxt] = 1
                stack.append((nxt, iter(sorted(deps.get(nxt, ())))))
    return order


def critical_path(run: RunLog) -> tuple[float, list[Job]]:
    """The longest chain of dependent timed jobs by summed wall time: (seconds, jobs in order)."""
    jobs = {j.jobid: j for j in run.timed_jobs}
    if not jobs:
        return 0.0, []
    deps = dependencies(run)
    best: dict[int, float] = {}
    prev: dict[int, int | None] = {}
    for jid in _order(jobs, deps):
        job = jobs[jid]
        w = (_job_end(job, run) - job.start).total_seconds()
        cands = [(best[d], d) for d in deps.get(jid, ()) if d in best]
        if cands:
            b, d = max(cands, key=lambda x: (x[0], -x[1]))
            best[jid], prev[jid] = b + w, d
        else:
            best[jid], prev[jid] = w, None
    end = max(best, key=lambda k: (best[k], -k))
    chain = []
    k = end
    while k is not None:
        chain.append(jobs[k])
        k = prev[k]
    return best[end], chain[::-1]


# ----------------------------------------------------------------------------- report
def _min(s: float) -> str:
    return f"{s / 60:.1f}"


def format_stage_table(rows: dict[str, StageRow], title: str, legend: bool = False) -> str:
    out = [title, "",
           "| stage | jobs | wall job-min | CPU-min | CPU/wall | jobs w/o CPU |",
           "|---|---:|---:|---:|---:|---:|"]
    tot = StageRow("total")
    for s in STAGES:
        r = rows[s]
        tot.jobs += r.jobs
        tot.wall_s += r.wall_s
        tot.cpu_s += r.cpu_s
        tot.no_cpu += r.no_cpu
        if r.jobs:
            out.append(f"| {s} | {r.jobs} | {_min(r.wall_s)} | {_min(r.cpu_s)} | "
                       f"{r.cpu_per_wall:.2f} | {r.no_cpu} |")
    out.append(f"| **total** | {tot.jobs} | {_min(tot.wall_s)} | {_min(tot.cpu_s)} | "
               f"{tot.cpu_per_wall:.2f} | {tot.no_cpu} |")
    if legend:
        out.append("")
        out.append("Stages: " + "; ".join(f"{s} = {STAGE_LABELS[s]}" for s in STAGES) + ".")
    return "\n".join(out)


def _bar(x: float, width: int = 20) -> str:
    n = int(round(max(0.0, min(1.0, x)) * width))
    return "#" * n + "." * (width - n)


def format_run(run: RunLog, bench: dict[str, Bench], bin_s: float = 300.0,
               cores: int | None = None) -> str:
    cores = cores or run.cores or 1
    timed = run.timed_jobs
    out = [f"## Run {os.path.basename(run.path)}", ""]
    if not timed or run.first is None:
        out.append("No timed jobs in this log (none ran, or Snakemake ran with --quiet).")
        return "\n".join(out)
    elapsed = (run.last - run.first).total_seconds()
    n_fin = sum(j.status == "finished" for j in timed)
    n_fail = sum(j.status == "failed" for j in timed)
    n_run = len(timed) - n_fin - n_fail
    out.append(f"{run.first:%Y-%m-%d %H:%M:%S} .. {run.last:%H:%M:%S}: {_min(elapsed)} min "
               f"on {cores} cores; {n_fin} jobs finished, {n_fail} failed, {n_run} unfinished.")
    out.append("")
    out.append(format_stage_table(stage_table(records_from_log(run, bench)),
                                  "Job time per stage, this run:"))
    out.append("")
    bins, overall = utilisation(run, cores, bin_s, bench)
    cpu_txt = f", benchmarked CPU {overall.cpu:.0%}" if overall.cpu is not None else ""
    out.append(f"Utilisation over the run: job slots {overall.slots:.0%} of {cores} cores{cpu_txt}.")
    win = training_window(run)
    if win is not None:
        _, wb = utilisation(run, cores, bin_s, bench, window=win)
        cpu_txt = f", CPU {wb.cpu:.0%}" if wb.cpu is not None else ""
        out.append(f"Between the first training start and the last training end "
                   f"({_min(win[1] - win[0])} min): slots {wb.slots:.0%}{cpu_txt}.")
    out.append("")
    out.append(f"Timeline ({bin_s / 60:g}-min bins; # = busy job slots / cores; cpu = "
               "benchmarked CPU / cores):")
    for b in bins:
        cpu = f"{b.cpu:4.0%}" if b.cpu is not None else "   -"
        out.append(f"  {b.start_s / 60:6.1f} min  {_bar(b.slots)} {b.slots:4.0%}  cpu {cpu}")
    out.append("")
    total, chain = critical_path(run)
    busy = sum(((_job_end(j, run) - j.start).total_seconds()) * min(j.threads, cores)
               for j in timed)
    out.append(f"Critical path: {_min(total)} min over {len(chain)} jobs "
               f"(run {_min(elapsed)} min; job-slot time / cores {_min(busy / cores)} min):")
    t0 = run.first
    for j in chain:
        w = (_job_end(j, run) - j.start).total_seconds()
        out.append(f"  +{(j.start - t0).total_seconds() / 60:6.1f} min  {w:8.0f} s  "
                   f"jobid {j.jobid:<4d} {j.label}")
    return "\n".join(out)


def latest_log(root: str = ".") -> str | None:
    logs = sorted(glob.glob(os.path.join(root, ".snakemake", "log", "*.snakemake.log")))
    return logs[-1] if logs else None


def profile_report(root: str = ".", logs: list[str] | None = None, bin_s: float = 300.0,
                   cores: int | None = None) -> str:
    """The whole text report: stage table over every benchmark file, then each log."""
    bench = read_benchmarks(root)
    out = ["# Run profile", "",
           format_stage_table(stage_table(records_from_benchmarks(bench)),
                              f"Job time per stage, every benchmark file under "
                              f"{os.path.join(root, 'results', 'benchmarks')} "
                              f"({len(bench)} files):", legend=True)]
    for path in logs or []:
        out += ["", format_run(parse_log(path), bench, bin_s, cores)]
    return "\n".join(out) + "\n"
