#!/usr/bin/env python
"""Cost of the layout study's stages: expert demos per demo, counterpart replays, and rollout
seconds per episode (CPU time of this process, one thread).

    python bench/layout_study.py [--image-size 64] [--episodes 8] [--horizon 300]

The rollout uses an untrained policy of the default architecture with the shared recipe
(config/config.yaml ``training.recipe``): it fails every episode, so each runs the full
``settle + horizon`` steps -- the worst case, which bounds the cost of a trained model's
episodes (those end at success).  The instruction embeddings are random vectors (the cost
does not depend on them).
"""
from __future__ import annotations

import os

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
import yaml

from ectlab.data.counterparts import build_counterparts
from ectlab.eval.rollout import FlowPolicyAdapter, RolloutConfig, evaluate
from ectlab.layout_study.cells import LAYOUT_CELLS, make_layout_episodes
from ectlab.layout_study.demos import generate_layout_demos
from ectlab.layout_study.family import OBJECTS, instruction, paraphrase
from ectlab.policy import PolicyConfig, make_policy
from ectlab.data.transforms import Transform


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--image-size", type=int, default=64)
    ap.add_argument("--episodes", type=int, default=8)
    ap.add_argument("--horizon", type=int, default=300)
    ap.add_argument("--demos", type=int, default=4)
    a = ap.parse_args()
    torch.set_num_threads(1)
    with tempfile.TemporaryDirectory() as d:
        t0 = time.process_time()
        p = Path(d) / "demos.hdf5"
        generate_layout_demos(p, "layout_can", "original", a.demos, 3 * a.demos, 0, 0.005, a.image_size, 20, 0.002)
        t_demo = (time.process_time() - t0) / a.demos
        t0 = time.process_time()
        build_counterparts(str(p), str(Path(d) / "cp.hdf5"), str(Path(d) / "cp.csv"), str(Path(d) / "cp.json"),
                           [Transform("mirror_x", "x")], a.image_size, 20, 0.002)
        t_replay = (time.process_time() - t0) / a.demos
    recipe = yaml.safe_load(Path("config/config.yaml").read_text())["training"]["recipe"]
    pol = make_policy(PolicyConfig.from_dict({"arch": "prefix", "image_size": a.image_size, "horizon": 16,
                                              **recipe["policy"]})).eval()
    rng = np.random.default_rng(0)
    texts = [instruction(o) for o in OBJECTS] + [paraphrase(o) for o in OBJECTS]
    emb = {s: (v / np.linalg.norm(v)).astype(np.float32) for s, v in ((s, rng.normal(size=384)) for s in texts)}
    counts = {c: 1 for c in LAYOUT_CELLS} | {"unseen_pos": max(1, a.episodes // 4)}
    eps = make_layout_episodes("unseen_pos", counts, seed=0, image_size=a.image_size)[: a.episodes]
    cfg = RolloutConfig(horizon={"layout": a.horizon}, n_exec=8, settle_steps=10, n_envs=8, torch_threads=1,
                        terminate_on_success=True)
    t0 = time.process_time()
    evaluate(FlowPolicyAdapter(pol, embeddings=emb, seed=0), eps, cfg)
    t_ep = (time.process_time() - t0) / len(eps)
    print(f"expert demo: {t_demo:.2f} s/demo; counterpart replay: {t_replay:.2f} s/replay; "
          f"rollout (full {a.horizon}-step horizon, {a.image_size} px): {t_ep:.2f} s/episode")


if __name__ == "__main__":
    main()
