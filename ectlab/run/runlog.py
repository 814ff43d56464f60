"""Reading what Snakemake itself writes about a run: the benchmark files
``results/benchmarks/**/*.tsv`` (:func:`read_benchmarks`: each benchmarked job's wall and CPU
seconds) and a run log ``.snakemake/log/*.snakemake.log`` (:func:`parse_log`: every job's
rule, ``jobid``, files, threads, start and end, and the cores).  The analysis on top of them
(stages, utilisation, critical path) is :mod:`ectlab.run.profile`.
"""
from __future__ import annotations

import csv
import glob
import math
import os
import re
from dataclasses import dataclass, field
from datetime import datetime

# ----------------------------------------------------------------------------- benchmarks
@dataclass
class Bench:
    """One benchmark file: wall and CPU seconds summed over its rows (one row per repeat)."""

    path: str  # relative to the root, e.g. results/benchmarks/demos/goal/goal_00.tsv
    s: float
    cpu_s: float | None  # None when Snakemake wrote NA (job ended before the first sample)
    max_rss_mb: float | None = None


def _num(x):
    try:
        v = float(x)
    except (TypeError, ValueError):
        return None
    return None if math.isnan(v) else v


def read_benchmark(path: str, rel: str | None = None) -> Bench:
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh, delimiter="\t"))
    s = sum(_num(r.get("s")) or 0.0 for r in rows)
    cpus = [_num(r.get("cpu_time")) for r in rows]
    cpu = None if not rows or any(c is None for c in cpus) else sum(cpus)
    rss = [v for v in (_num(r.get("max_rss")) for r in rows) if v is not None]
    return Bench(rel or path, s, cpu, max(rss) if rss else None)


def read_benchmarks(root: str = ".") -> dict[str, Bench]:
    """Every ``results/benchmarks/**/*.tsv`` under `root`, keyed by its path from `root`."""
    base = os.path.join(root, "results", "benchmarks")
    out = {}
    for p in sorted(glob.glob(os.path.join(base, "**", "*.tsv"), recursive=True)):
        rel = os.path.relpath(p, root).replace(os.sep, "/")
        out[rel] = read_benchmark(p, rel)
    return out


# ----------------------------------------------------------------------------- the log
_TS = re.compile(r"^\[(\w{3} \w{3} +\d{1,2} \d\d:\d\d:\d\d \d{4})\]\s*$")
_RULE = re.compile(r"^(?:local)?(?:rule|checkpoint) (\S+):\s*$")
_ERROR = re.compile(r"^Error in rule (\S+):\s*$")
_FIELD = re.compile(r"^\s{4}(\w+): ?(.*)$")
_FINISHED = re.compile(r"^Finished job(?:id:)? (\d+)")
_CORES = re.compile(r"^Provided cores: (\d+)")


def parse_timestamp(text: str) -> datetime:
    return datetime.strptime(" ".join(text.split()), "%a %b %d %H:%M:%S %Y")


def _files(value: str) -> list[str]:
    return [f.strip() for f in value.split(", ") if f.strip()]


@dataclass
class Job:
    jobid: int
    rule: str
    start: datetime | None = None
    end: datetime | None = None
    status: str = "running"  # running (no end in the log) | finished | failed
    inputs: list[str] = field(default_factory=list)
    outputs: list[str] = field(default_factory=list)
    benchmark: str | None = None
    wildcards: str = ""
    threads: int = 1

    @property
    def wall_s(self) -> float | None:
        if self.start is None or self.end is None:
            return None
        return (self.end - self.start).total_seconds()

    @property
    def label(self) -> str:
        return f"{self.rule}[{self.wildcards}]" if self.wildcards else self.rule


@dataclass
class RunLog:
    path: str
    cores: int | None
    jobs: dict[int, Job]
    first: datetime | None  # first time stamp in the log
    last: datetime | None  # last time stamp in the log

    @property
    def timed_jobs(self) -> list[Job]:
        return [j for j in self.jobs.values() if j.start is not None]


def parse_log(path: str) -> RunLog:
    """Jobs, their start/end times, files and threads from one Snakemake log."""
    with open(path, errors="replace") as fh:
        lines = fh.read().splitlines()
    jobs: dict[int, Job] = {}
    cores = None
    ts = first = last = None
    block = None  # (kind "rule" | "error", rule name, fields, stamp) being read

    def close():
        nonlocal block
        if block is None:
            return
        kind, name, fields, when = block
        block = None
        if "jobid" not in fields:
            return
        jid = int(fields["jobid"])
        if kind == "rule":
            job = jobs.setdefault(jid, Job(jid, name))
            job.rule = name
            job.start = when
            job.inputs = _files(fields.get("input", ""))
            job.outputs = _files(fields.get("output", ""))
            job.benchmark = fields.get("benchmark") or None
            job.wildcards = fields.get("wildcards", "")
            job.threads = int(fields.get("threads", 1))
        else:
            job = jobs.setdefault(jid, Job(jid, name))
            job.end = when
            job.status = "failed"

    for line in lines:
        m = _TS.match(line)
        if m:
            close()
            ts = parse_timestamp(m.group(1))
            first = first or ts
            last = ts
            continue
        if block is not None:
            f = _FIELD.match(line)
            if f:
                block[2][f.group(1)] = f.group(2).strip()
                continue
            close()
        m = _RULE.match(line)
        if m:
            block = ("rule", m.group(1), {}, ts)
            continue
        m = _ERROR.match(line)
        if m:
            block = ("error", m.group(1), {}, ts)
            continue
        m = _FINISHED.match(line)
        if m:
            jid = int(m.group(1))
            if jid in jobs:
                jobs[jid].end = ts
                jobs[jid].status = "finished"
            continue
        m = _CORES.match(line)
        if m:
            cores = int(m.group(1))
    close()
    return RunLog(path, cores, jobs, first, last)
