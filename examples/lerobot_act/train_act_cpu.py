"""Train LeRobot's ACT on an ectlab LeRobot export on a small CPU: LeRobot's own model,
loss and normalisation (``ACTPolicy.forward``, ``make_pre_post_processors`` with the
export's ``meta/stats.json``), but the camera frames decoded once into memory instead of
per sample (``lerobot-train`` decodes every sample's frames from the mp4, which on a shared
2-core machine cost ~4 CPU s per batch of 8).  Runs in the LeRobot venv; writes a
``pretrained_model`` directory that ``serve_act.py`` (and LeRobot's ``from_pretrained``)
loads::

    /work/lerobot_venv/bin/python examples/lerobot_act/train_act_cpu.py EXPORT_DIR OUT_DIR \\
        --episodes train_episodes.json --steps 1000 --batch-size 8

``lerobot-train`` takes the same data (docs/lerobot_worked_example.md gives the command).
"""
import argparse
import json
import time
from pathlib import Path

import av
import numpy as np
import pandas as pd
import torch

CAMS = ("observation.images.agentview", "observation.images.wrist")


def decode(path: Path) -> np.ndarray:
    """Every frame of one mp4 as (N, H, W, 3) uint8."""
    with av.open(str(path)) as c:
        return np.stack([f.to_ndarray(format="rgb24") for f in c.decode(video=0)])


def load(root: Path, episodes):
    data = pd.concat([pd.read_parquet(p) for p in sorted((root / "data").glob("*/*.parquet"))], ignore_index=True)
    eps = pd.concat([pd.read_parquet(p) for p in sorted((root / "meta/episodes").glob("*/*.parquet"))],
                    ignore_index=True)
    fps = json.loads((root / "meta/info.json").read_text())["fps"]
    frames = {}
    for cam in CAMS:
        files = {}
        out = np.zeros((len(data),), dtype=object)
        for _, e in eps.iterrows():
            key = (int(e[f"videos/{cam}/chunk_index"]), int(e[f"videos/{cam}/file_index"]))
            if key not in files:
                files[key] = decode(root / "videos" / cam / f"chunk-{key[0]:03d}" / f"file-{key[1]:03d}.mp4")
            lo, hi = int(e["dataset_from_index"]), int(e["dataset_to_index"])
            first = int(round(float(e[f"videos/{cam}/from_timestamp"]) * fps))
            for j, row in enumerate(range(lo, hi)):
                out[row] = files[key][first + j]
        frames[cam] = np.stack(out)
    keep = np.isin(data["episode_index"].to_numpy(), np.asarray(episodes)) if episodes is not None else \
        np.ones(len(data), bool)
    return data, frames, keep


def main(argv=None) -> int:
    from lerobot.datasets.lerobot_dataset import LeRobotDatasetMetadata
    from lerobot.datasets.utils import dataset_to_policy_features
    from lerobot.policies.act.configuration_act import ACTConfig
    from lerobot.policies.act.modeling_act import ACTPolicy
    from lerobot.policies.factory import make_pre_post_processors
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("export")
    ap.add_argument("out")
    ap.add_argument("--episodes", help="JSON list of episode indices to train on (default: all)")
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--max-minutes", type=float, default=None, help="stop early (wall clock) and save")
    ap.add_argument("--batch-size", type=int, default=8)
    ap.add_argument("--chunk", type=int, default=16)
    ap.add_argument("--lr", type=float, default=1e-4)
    ap.add_argument("--save-every", type=int, default=250)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=2)
    a = ap.parse_args(argv)
    torch.manual_seed(a.seed)
    torch.set_num_threads(a.threads)
    rng = np.random.default_rng(a.seed)
    root, out = Path(a.export), Path(a.out)
    t0, c0 = time.time(), time.process_time()
    meta = LeRobotDatasetMetadata("ectlab/export", root=root)
    feats = dataset_to_policy_features(meta.features)
    cfg = ACTConfig(input_features={k: v for k, v in feats.items() if k != "action"},
                    output_features={"action": feats["action"]}, device="cpu", chunk_size=a.chunk,
                    n_action_steps=a.chunk // 2, pretrained_backbone_weights=None, dim_model=256, n_heads=8,
                    dim_feedforward=1024, n_encoder_layers=2, n_decoder_layers=1, n_vae_encoder_layers=2,
                    optimizer_lr=a.lr, optimizer_lr_backbone=a.lr, push_to_hub=False)
    policy = ACTPolicy(cfg).train()
    pre, post = make_pre_post_processors(cfg, dataset_stats=meta.stats)
    data, frames, keep = load(root, json.loads(Path(a.episodes).read_text()) if a.episodes else None)
    state = np.stack(data["observation.state"].to_numpy()).astype(np.float32)
    action = np.stack(data["action"].to_numpy()).astype(np.float32)
    ep = data["episode_index"].to_numpy()
    rows = np.flatnonzero(keep)
    print(f"{len(rows)} frames of {len(np.unique(ep[rows]))} episodes; decoded in {time.time() - t0:.0f} s", flush=True)
    optim = torch.optim.AdamW(policy.get_optim_params(), lr=a.lr, weight_decay=cfg.optimizer_weight_decay)
    H, log = a.chunk, []

    def batch(idx):
        t = idx[:, None] + np.arange(H)[None]
        pad = (t >= len(ep)) | (ep[np.minimum(t, len(ep) - 1)] != ep[idx][:, None])
        t = np.where(pad, idx[:, None], t)                  # padded steps: any valid row (the loss masks them)
        b = {c: torch.from_numpy(frames[c][idx]).permute(0, 3, 1, 2).float() / 255 for c in CAMS}
        b["observation.state"] = torch.from_numpy(state[idx])
        b["action"] = torch.from_numpy(action[t])
        b["action_is_pad"] = torch.from_numpy(pad)
        b["task"] = [""] * len(idx)
        return b

    def save(step):
        policy.save_pretrained(out)
        pre.save_pretrained(out)
        post.save_pretrained(out)
        (out / "train_log.json").write_text(json.dumps(
            {"step": step, "batch_size": a.batch_size, "frames": int(len(rows)), "lr": a.lr,
             "wall_minutes": round((time.time() - t0) / 60, 2),
             "cpu_minutes": round((time.process_time() - c0) / 60, 2), "loss": log}, indent=1))

    step = 0
    for step in range(1, a.steps + 1):
        loss, parts = policy.forward(pre(batch(rng.choice(rows, a.batch_size))))
        optim.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(policy.parameters(), 10.0)
        optim.step()
        if step % 25 == 0 or step == 1:
            log.append([step, round(float(loss), 4), round(time.time() - t0, 1)])
            print(f"step {step} loss {float(loss):.4f} {parts} {time.time() - t0:.0f} s", flush=True)
        if step % a.save_every == 0:
            save(step)
        if a.max_minutes is not None and time.time() - t0 > 60 * a.max_minutes:
            break
    save(step)
    print(f"saved {out} at step {step}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
