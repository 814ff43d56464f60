"""Episode files: :func:`save_episodes` / :func:`load_episodes` (HDF5, one group per
episode with its scene JSON, goals, instructions and the full initial simulator state
after reset, the role of LIBERO's init-state files); :func:`write_cell_file` writes one
file per suite and cell (``<dir>/<suite>/<cell>.hdf5``, :func:`episode_file`)."""
from __future__ import annotations

import json
import os
from pathlib import Path

import h5py
import numpy as np

from ...io.atomic import atomic_path
from ... import __version__
from ...io import as_str, episode_names, open_episode_file
from .episode import Episode
from .generation import make_suite_cell

FORMAT_VERSION = 1
_SCALARS = ("suite", "task", "cell", "episode", "counterfactual", "instruction", "cell_instruction",
            "source_instruction", "image_size", "control_hz", "physics_dt", "seed", "protocol")
_JSON = ("goals", "source_goals", "info")


def save_episodes(path: str | os.PathLike, episodes: list[Episode]) -> Path:
    """Write episodes to an HDF5 file (atomically: a temporary name, then renamed)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp, h5py.File(tmp, "w") as f:
        f.attrs.update({"format_version": FORMAT_VERSION, "kind": "ectlab_eval_episodes",
                        "ectlab_version": __version__, "n_episodes": len(episodes),
                        "suites": json.dumps(sorted({e.suite for e in episodes})),
                        "cells": json.dumps(sorted({e.cell for e in episodes}))})
        grp = f.create_group("episodes")
        for k, e in enumerate(episodes):
            g = grp.create_group(f"ep_{k:06d}")
            for a in _SCALARS:
                v = getattr(e, a)
                g.attrs[a] = bool(v) if isinstance(v, (bool, np.bool_)) else v
            for a in _JSON:
                g.attrs[a] = json.dumps(getattr(e, a), sort_keys=True)
            g.attrs["scene"] = e.scene_json
            g.create_dataset("init_state", data=np.asarray(e.init_state, dtype=np.float64))
    return path


def _goal_tuple(x) -> tuple:
    return tuple(tuple(g) for g in x)


def load_episodes(path: str | os.PathLike) -> list[Episode]:
    """Read :func:`save_episodes`' file; a missing or malformed file raises EpisodeFileError."""
    with open_episode_file(path) as f:
        out = []
        for name in episode_names(f):
            g = f["episodes"][name]
            a = {k: g.attrs[k] for k in _SCALARS}
            s = as_str
            out.append(Episode(
                suite=s(a["suite"]), task=s(a["task"]), cell=s(a["cell"]), episode=int(a["episode"]),
                counterfactual=bool(a["counterfactual"]), instruction=s(a["instruction"]),
                cell_instruction=s(a["cell_instruction"]), source_instruction=s(a["source_instruction"]),
                goals=_goal_tuple(json.loads(g.attrs["goals"])),
                source_goals=_goal_tuple(json.loads(g.attrs["source_goals"])),
                scene_json=s(g.attrs["scene"]), init_state=g["init_state"][()],
                image_size=int(a["image_size"]), control_hz=float(a["control_hz"]),
                physics_dt=float(a["physics_dt"]), seed=int(a["seed"]), protocol=s(a["protocol"]),
                info=json.loads(g.attrs["info"])))
    return out


def episode_file(out_dir: str | os.PathLike, suite: str, cell: str) -> Path:
    return Path(out_dir) / suite / f"{cell}.hdf5"


def write_cell_file(out_dir: str | os.PathLike, suite: str, cell: str, n: int, seed: int,
                    tasks: list[str] | None = None, **kw) -> Path:
    """All tasks' episodes of one suite and cell -> ``<out_dir>/<suite>/<cell>.hdf5``."""
    eps = make_suite_cell(suite, cell, n, seed, tasks=tasks, **kw)
    return save_episodes(episode_file(out_dir, suite, cell), eps)
