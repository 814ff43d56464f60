"""Snakemake script for rule `evaluate_external`: a configured policy on one suite's episodes."""

import os
import sys

snakemake = globals()["snakemake"]  # injected by Snakemake's `script:` directive
os.environ["OMP_NUM_THREADS"] = str(snakemake.threads)
log = open(snakemake.log[0], "w", buffering=1)
os.dup2(log.fileno(), 1)
os.dup2(log.fileno(), 2)
sys.stdout = sys.stderr = log

from ectlab.eval.external import evaluate_external  # noqa: E402

p = snakemake.params
print(evaluate_external(policy=p.policy, kwargs=dict(p.kwargs), name=snakemake.wildcards.name,
                        episode_files=list(snakemake.input.episodes), out_path=snakemake.output[0],
                        n_envs=p.n_envs, n_exec=p.n_exec, settle_steps=p.settle_steps, horizon=p.horizon,
                        terminate_on_success=p.terminate_on_success))
