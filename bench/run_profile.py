"""Measured profile of a Snakemake run (issue 22, part 1): CPU-minutes and wall job-minutes
per stage, the cores' utilisation over the run (a text timeline), and the critical path.

Reads only what Snakemake wrote: ``ROOT/results/benchmarks/**/*.tsv`` (every benchmarked
job, whichever invocation ran it) and one or more run logs (default: the newest
``ROOT/.snakemake/log/*.snakemake.log``).  Per log: the stage table of that run's jobs
(benchmark numbers where a job has one, the log's start-to-finish time otherwise), busy job
slots / cores and benchmarked CPU / cores per time bin, the same between the first training
start and the last training end, and the longest chain of dependent jobs by wall time
(dependencies from the log's ``input:``/``output:`` lines).  The parsing is
:mod:`ectlab.run.profile`.

Usage:  python bench/run_profile.py [--root DIR] [--log FILE ...|--all-logs]
        [--bin-min 5] [--cores N]
"""
from __future__ import annotations

import argparse
import glob
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from ectlab.run.profile import latest_log, profile_report  # noqa: E402


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--root", default=".", help="directory holding results/ and .snakemake/")
    ap.add_argument("--log", nargs="+", default=None, help="Snakemake log file(s) to profile")
    ap.add_argument("--all-logs", action="store_true", help="every log under ROOT/.snakemake/log")
    ap.add_argument("--bin-min", type=float, default=5.0, help="timeline bin, minutes")
    ap.add_argument("--cores", type=int, default=None,
                    help="cores to measure against (default: the log's 'Provided cores')")
    a = ap.parse_args(argv)
    if a.all_logs:
        logs = sorted(glob.glob(os.path.join(a.root, ".snakemake", "log", "*.snakemake.log")))
    elif a.log:
        logs = a.log
    else:
        last = latest_log(a.root)
        logs = [last] if last else []
    sys.stdout.write(profile_report(a.root, logs, a.bin_min * 60.0, a.cores))


if __name__ == "__main__":
    main()
