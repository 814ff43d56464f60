"""Snakemake script for rule `filmstrips`: rollout filmstrips and videos of one model on one suite."""

import os
import sys

snakemake = globals()["snakemake"]  # injected by Snakemake's `script:` directive
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
os.environ["OMP_NUM_THREADS"] = str(snakemake.threads)
log = open(snakemake.log[0], "w", buffering=1)
os.dup2(log.fileno(), 1)
os.dup2(log.fileno(), 2)
sys.stdout = sys.stderr = log

from ectlab.eval.pipeline import model_filmstrips  # noqa: E402

p = snakemake.params
paths = model_filmstrips(policy_path=snakemake.input.policy, episode_files=list(snakemake.input.episodes),
                         embeddings=snakemake.input.embeddings, out_dir=snakemake.output[0],
                         episode_ids=list(p.episode_ids), n_frames=p.n_frames, n_exec=p.n_exec,
                         settle_steps=p.settle_steps, horizon=p.horizon,
                         terminate_on_success=p.terminate_on_success, torch_threads=p.torch_threads, seed=p.seed,
                         video=p.video, video_size=p.video_size)
print("\n".join(paths))
