"""Reading evaluation-episode files (written by :func:`ectlab.eval.cells.save_episodes`:
file attrs ``kind="ectlab_eval_episodes"``, ``episodes/ep_<k:06d>`` groups with scalar and
JSON attributes, the scene JSON and ``init_state``)."""
from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Iterable

import h5py

from .attrs import as_str
from .hdf5 import open_hdf5

__all__ = ["EpisodeFileError", "open_episode_file", "episode_names", "scene_layout", "delivered_texts"]

KIND = "ectlab_eval_episodes"


class EpisodeFileError(RuntimeError):
    """An episode file is missing or not in the expected layout (the message names the path)."""


def open_episode_file(path: str | os.PathLike) -> h5py.File:
    """Open an episode file read-only; a missing, corrupt or foreign file raises
    :class:`EpisodeFileError` naming it."""
    path = Path(path)
    f = open_hdf5(path, EpisodeFileError, "episode file")
    if f.attrs.get("kind") != KIND or "episodes" not in f:
        f.close()
        raise EpisodeFileError(f"not an ectlab episode file: {path}")
    return f


def episode_names(f: h5py.File) -> list[str]:
    """The episode group names of an open episode file, in stored order (zero-padded)."""
    return sorted(f["episodes"].keys())


def scene_layout(scene_json: str | bytes) -> dict[str, list[float]]:
    """Entity -> ``[x, y, yaw]`` of every fixture and object of a stored scene's JSON."""
    d = json.loads(scene_json)
    return {x["name"]: [float(x["pos"][0]), float(x["pos"][1]), float(x.get("yaw", 0.0))]
            for x in (*d["fixtures"], *d["objects"])}


def delivered_texts(episode_files: Iterable[str | os.PathLike]) -> list[str]:
    """Every instruction text the stored episodes deliver to a policy (each episode's
    ``instruction`` attribute, :attr:`ectlab.eval.cells.Episode.instruction`), sorted and
    unique.  Reads the attribute only (no scene, no simulator, no evaluation code), so the
    embedding stage that calls it does not depend on :mod:`ectlab.eval`."""
    texts: set[str] = set()
    for p in episode_files:
        with open_episode_file(p) as f:
            for name in episode_names(f):
                texts.add(as_str(f["episodes"][name].attrs["instruction"]))
    return sorted(texts)
