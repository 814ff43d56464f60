"""Filmstrips (and videos) of rollouts: :func:`save_filmstrips`."""
from __future__ import annotations

import os
from pathlib import Path
from typing import Sequence

import numpy as np

from ..cells import Episode
from .config import RolloutConfig
from .lockstep import evaluate


def save_filmstrips(policy, episodes: Sequence[Episode], out_dir: str | os.PathLike,
                    episode_ids: Sequence[int] = (0,), n_frames: int = 8, cfg: RolloutConfig | None = None,
                    upscale: int = 2, model_info: dict | None = None, video: bool = False,
                    video_size: int = 256) -> list[Path]:
    """Roll out the episodes whose index is in ``episode_ids`` and save one PNG per episode:
    ``n_frames`` agentview frames evenly spaced over the episode, left to right
    (``<suite>_<task>_<cell>_ep<k>.png``). ``video`` also saves the same rollout's agentview
    frame of every control step as ``<suite>_<task>_<cell>_ep<k>.mp4`` at the control rate,
    upscaled to at least ``video_size`` px (:func:`ectlab.eval.video.write_mp4`). Returns the
    paths (each PNG, then its mp4)."""
    from PIL import Image
    chosen = [e for e in episodes if e.episode in set(episode_ids)]
    recs = evaluate(policy, chosen, cfg, model_info=model_info, frames=n_frames, video=video)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for e, r in zip(chosen, recs):
        strip = np.concatenate(r["_frames"], axis=1)
        if upscale > 1:
            strip = strip.repeat(upscale, 0).repeat(upscale, 1)
        p = out_dir / f"{e.suite}_{e.task}_{e.cell}_ep{e.episode}.png"
        Image.fromarray(strip).save(p)
        paths.append(p)
        if video:
            from ..video import write_mp4
            paths.append(write_mp4(p.with_suffix(".mp4"), r["_video"], fps=e.control_hz, min_size=video_size))
    return paths
