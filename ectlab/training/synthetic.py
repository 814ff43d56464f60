"""Small synthetic demo files in the ectlab HDF5 layout, for tests and benchmarks.

Each demo has a random target position drawn per demo; the agent-view image shows a
bright square at the target, and actions point the end effector at it (a learnable,
scene-dependent mapping).  :func:`write_mirrored_counterparts` mirrors a file left-right
(images flipped, y actions negated) and returns the matching pair index.
"""
from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Sequence

import h5py
import numpy as np
import pandas as pd

from ..io import demo_names, open_demo_file


def _demo(rng: np.random.Generator, T: int, size: int):
    target = rng.uniform(-1, 1, 2)
    ee = np.zeros((T, 3), np.float32)
    acts = np.zeros((T, 7), np.float32)
    pos = rng.uniform(-0.2, 0.2, 3)
    for t in range(T):
        ee[t] = pos
        d = np.concatenate([target, [0.0]]) - pos
        acts[t, :3] = np.clip(d * 3, -1, 1)
        acts[t, 3:6] = 0.1 * np.sin(t / 3 + target[0])
        acts[t, 6] = 1.0 if t > T // 2 else -1.0
        pos = pos + 0.05 * acts[t, :3]
    img = rng.integers(0, 40, (T, size, size, 3), dtype=np.uint8)
    cx = int((target[0] + 1) / 2 * (size - 6)) + 3
    cy = int((target[1] + 1) / 2 * (size - 6)) + 3
    img[:, cy - 3:cy + 3, cx - 3:cx + 3, 0] = 255
    wrist = rng.integers(0, 255, (T, size, size, 3), dtype=np.uint8)
    quat = np.tile(np.array([1, 0, 0, 0], np.float32), (T, 1))
    grip = ((acts[:, 6:7] + 1) * 0.02).astype(np.float32)
    joints = rng.normal(0, 0.3, (T, 6)).astype(np.float32)
    return img, wrist, ee, quat, grip, joints, acts, target


def _write_group(g: h5py.Group, T: int, av, wr, ee, quat, grip, joints, acts, attrs: dict) -> None:
    obs = g.create_group("obs")
    obs.create_dataset("agentview_rgb", data=av)
    obs.create_dataset("eye_in_hand_rgb", data=wr)
    obs.create_dataset("ee_pos", data=ee)
    obs.create_dataset("ee_quat", data=quat)
    obs.create_dataset("gripper_qpos", data=grip)
    obs.create_dataset("joint_pos", data=joints)
    g.create_dataset("actions", data=acts)
    g.create_dataset("states", data=np.zeros((T, 4), np.float64))
    rew = np.zeros(T, np.float32)
    rew[-1] = 1
    g.create_dataset("rewards", data=rew)
    g.create_dataset("dones", data=(rew > 0).astype(np.uint8))
    g.attrs["num_samples"] = T
    for k, v in attrs.items():
        g.attrs[k] = v


def write_synthetic_demos(path: str | os.PathLike, n_demos: int = 4, lengths: int | Sequence[int] = 12,
                          image_size: int = 32, suite: str = "synth", task: str = "task_00",
                          instruction: str = "put the red block on the plate", seed: int = 0) -> Path:
    """Write ``n_demos`` synthetic demos; ``lengths`` is one T or a list of per-demo T."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    lens = [int(lengths)] * n_demos if np.isscalar(lengths) else [int(x) for x in lengths]
    with h5py.File(path, "w") as f:
        data = f.create_group("data")
        for i, T in enumerate(lens):
            *parts, target = _demo(rng, T, image_size)
            _write_group(data.create_group(f"demo_{i}"), T, *parts,
                         {"instruction": instruction, "suite": suite, "task": task, "seed": seed,
                          "scene": json.dumps({"synthetic": True, "demo": i}),
                          "layout": json.dumps({"target": [float(target[0]), float(target[1]), 0.0]})})
        f.attrs.update({"suite": suite, "task": task, "instruction": instruction,
                        "env_args": json.dumps({"image_size": image_size, "control_hz": 20}),
                        "total": int(sum(lens)), "attempts": len(lens), "successes": len(lens)})
    return path


def write_mirrored_counterparts(src: str | os.PathLike, dst: str | os.PathLike,
                                length_delta: int = 0) -> pd.DataFrame:
    """Mirror every demo of ``src`` into ``dst`` (optionally ``length_delta`` steps longer,
    by repeating the last step) and return the pair index (one row per demo)."""
    rows = []
    with open_demo_file(src) as fs, h5py.File(dst, "w") as fd:
        for k, v in fs.attrs.items():
            fd.attrs[k] = v
        data = fd.create_group("data")
        for name in demo_names(fs):
            g = fs["data"][name]
            T = int(g.attrs["num_samples"])
            ext = np.r_[np.arange(T), np.full(max(length_delta, 0), T - 1)].astype(int)
            get = lambda key: np.asarray(g[key][()])[ext]  # noqa: E731
            av = get("obs/agentview_rgb")[:, :, ::-1].copy()
            wr = get("obs/eye_in_hand_rgb")[:, :, ::-1].copy()
            ee = get("obs/ee_pos").copy()
            ee[:, 1] *= -1
            acts = get("actions").copy()
            acts[:, 1] *= -1
            attrs = {k: g.attrs[k] for k in g.attrs if k != "num_samples"}
            if "layout" in attrs:                 # the image is flipped left-right: target x mirrored
                lay = json.loads(attrs["layout"])
                attrs["layout"] = json.dumps({k: [-v[0], v[1], v[2]] for k, v in lay.items()})
            _write_group(data.create_group(name), len(ext), av, wr, ee, get("obs/ee_quat"), get("obs/gripper_qpos"),
                         get("obs/joint_pos"), acts, attrs)
            rows.append({"suite": str(fs.attrs["suite"]), "task": str(fs.attrs["task"]),
                         "instruction": str(g.attrs["instruction"]), "source_file": str(src), "source_demo": name,
                         "counterpart_file": str(dst), "counterpart_demo": name, "transform": "mirror_x"})
    return pd.DataFrame(rows)
