"""Snakemake script for rule `mech_readout`: one diagnosis model."""

import os
import sys

snakemake = globals()["snakemake"]  # injected by Snakemake's `script:` directive
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
os.environ["OMP_NUM_THREADS"] = str(snakemake.threads)
log = open(snakemake.log[0], "w", buffering=1)
os.dup2(log.fileno(), 1)
os.dup2(log.fileno(), 2)
sys.stdout = sys.stderr = log

import torch  # noqa: E402

from ectlab.mech.pipeline import readout_job  # noqa: E402

torch.set_num_threads(snakemake.threads)
p = snakemake.params
i = snakemake.input
print(readout_job(policy_path=i.policy, records_path=i.records, labels_path=i.labels,
                  episode_files=list(i.episodes), demo_files=list(i.demos), embeddings=i.embeddings,
                  out_path=snakemake.output[0], suite=p.suite, trained_tasks=list(p.tasks),
                  min_queries=p.min_queries, max_per_task=p.max_per_task, settle_steps=p.settle_steps,
                  seed=p.seed, model_info=dict(p.model_info)))
