"""CPU time of Snakemake's own (master) process during a real run (issue 22, part 4).

Runs Snakemake in this process (``snakemake.cli.main``) and, when it exits, prints one JSON
line: wall seconds, the master's own CPU seconds (``getrusage(RUSAGE_SELF)``: every thread
of the Snakemake process, not its jobs), the CPU of its waited-for children (the jobs, and
the ILP selector's CBC solver, which runs as a child process), how many scheduling passes
the master made (``JobScheduler.job_selector`` calls) and how many of them ran a job selector
with free cores.  Nothing in the workflow is changed; the counters wrap two methods.

Usage (the arguments after ``--`` go to Snakemake unchanged):

  python bench/scheduler_overhead.py -- -j2 results/tables/demo_stats.csv \\
      --configfile config/smoke.yaml [--scheduler greedy]

  python bench/scheduler_overhead.py --synthetic DIR -- -j2 [--scheduler greedy]
      a throwaway workflow in DIR whose jobs only sleep: 40 short jobs, then 8 long ones
      while 30 more wait (by priority), the shape of a real run where many ready jobs wait
      for the two cores while long training jobs run; its jobs cost almost no CPU, so the
      master's CPU is the scheduling overhead.
"""
from __future__ import annotations

import argparse
import atexit
import json
import os
import resource
import sys
import time

SYNTHETIC = r'''
N_SHORT, N_LONG, N_TAIL, N_INPUTS = 40, 8, 30, 200
INPUTS = [f"in/{k}.txt" for k in range(N_INPUTS)]

rule all:
    input:
        expand("out/short_{i}.txt", i=range(N_SHORT)),
        expand("out/long_{i}.txt", i=range(N_LONG)),
        expand("out/tail_{i}.txt", i=range(N_TAIL)),

rule inputs:
    output: INPUTS
    shell: "touch {output}"

rule short:
    input: lambda wc: INPUTS[int(wc.i) % 20::20]
    output: "out/short_{i}.txt"
    priority: 20
    shell: "sleep 0.5; touch {output}"

rule long:
    input: lambda wc: INPUTS[int(wc.i) % 10::10]
    output: "out/long_{i}.txt"
    priority: 10
    shell: "sleep 10; touch {output}"

rule tail:
    input: lambda wc: INPUTS[int(wc.i) % 20::20]
    output: "out/tail_{i}.txt"
    shell: "sleep 0.2; touch {output}"
'''


def _instrument(counts):
    from snakemake.scheduling.job_scheduler import JobScheduler

    sel = JobScheduler.job_selector

    def job_selector(self, jobs):
        counts["passes"] += 1
        if self.resources.get("_cores", 1) > 0:
            counts["selections"] += 1
        return sel(self, jobs)

    JobScheduler.job_selector = job_selector
    reeval = JobScheduler._schedule_reevalutation

    def schedule_reevaluation(self, delay):
        counts["timers"] += 1
        return reeval(self, delay)

    JobScheduler._schedule_reevalutation = schedule_reevaluation


def main():
    argv = sys.argv[1:]
    sm_args = argv[argv.index("--") + 1:] if "--" in argv else []
    own = argv[: argv.index("--")] if "--" in argv else argv
    ap = argparse.ArgumentParser()
    ap.add_argument("--synthetic", default=None, help="write and run the synthetic workflow here")
    ap.add_argument("--label", default="", help="free text copied into the JSON line")
    a = ap.parse_args(own)
    if a.synthetic:
        os.makedirs(a.synthetic, exist_ok=True)
        with open(os.path.join(a.synthetic, "Snakefile"), "w") as fh:
            fh.write(SYNTHETIC)
        sm_args = ["-s", os.path.join(a.synthetic, "Snakefile"), "-d", a.synthetic] + sm_args
    counts = {"passes": 0, "selections": 0, "timers": 0}
    _instrument(counts)
    t0 = time.time()

    def report():
        me = resource.getrusage(resource.RUSAGE_SELF)
        ch = resource.getrusage(resource.RUSAGE_CHILDREN)
        print(json.dumps({
            "label": a.label, "args": sm_args, "wall_s": round(time.time() - t0, 2),
            "master_cpu_s": round(me.ru_utime + me.ru_stime, 2),
            "children_cpu_s": round(ch.ru_utime + ch.ru_stime, 2), **counts,
        }), file=sys.stderr, flush=True)

    atexit.register(report)
    from snakemake.cli import main as snakemake_main

    snakemake_main(sm_args)


if __name__ == "__main__":
    main()
