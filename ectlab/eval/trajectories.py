"""Rollout and demonstration trajectories and their nearest demonstration (the
trajectory side of the behaviour labels, :mod:`ectlab.eval.labels`).

* **Nearest-demonstration (NN) task**: the task of the training demonstration nearest to
  the executed trajectory, under two metrics:

  - ``euclid``: EEF position (3) + gripper opening (1) trajectories, the idle tail trimmed
    (samples after the last one more than 1 cm / 5 mm of opening away from the final
    state), linearly resampled to ``RESAMPLE_LEN`` samples; distance = RMS over samples of
    the 4-d Euclidean difference (metres);
  - ``dtw``: EEF position + the position of the *moved object* (the object displaced most,
    or if none moved > 2 cm, the object nearest the EEF's lowest point), both trimmed and
    resampled to ``DTW_LEN`` samples; dynamic time warping with the 6-d Euclidean step
    cost, divided by the two lengths' sum.
"""
from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

RESAMPLE_LEN = 50
DTW_LEN = 40
THRESHOLD_PERCENTILE = 95.0
IDLE_POS_TOL = 0.01
IDLE_GRIP_TOL = 0.005
MOVED_TOL = 0.02
METRICS = ("euclid", "dtw")


def record_field(record, key, default=None):
    """``record[key]`` (a dict or a DataFrame row), ``default`` when missing, None or NaN."""
    v = record.get(key, default) if hasattr(record, "get") else default
    if v is None or (isinstance(v, float) and np.isnan(v)):
        return default
    return v


@dataclass
class Trajectory:
    """A sampled trajectory: EEF (T, 3), gripper opening (T,), object positions {name: (T, 3)}."""
    eef: np.ndarray
    grip: np.ndarray
    objects: dict[str, np.ndarray] = field(default_factory=dict)


# ----------------------------------------------------------------------------- features
def active_length(eef: np.ndarray, grip: np.ndarray) -> int:
    """Samples up to and including the last one that differs from the final state."""
    d = np.linalg.norm(eef - eef[-1], axis=1)
    g = np.abs(grip - grip[-1])
    moving = np.nonzero((d > IDLE_POS_TOL) | (g > IDLE_GRIP_TOL))[0]
    return int(moving[-1]) + 2 if len(moving) else 1


def resample(x: np.ndarray, n: int) -> np.ndarray:
    """Linear resampling of a (T, D) sequence to (n, D) over normalised time."""
    x = np.asarray(x, dtype=float)
    if x.ndim == 1:
        x = x[:, None]
    if len(x) == 1:
        return np.repeat(x, n, axis=0)
    src = np.linspace(0.0, 1.0, len(x))
    dst = np.linspace(0.0, 1.0, n)
    return np.stack([np.interp(dst, src, x[:, k]) for k in range(x.shape[1])], axis=1)


def moved_object_track(tr: Trajectory) -> np.ndarray:
    """(T, 3) track of the object moved most, else the object nearest the EEF's lowest point."""
    if not tr.objects:
        return np.zeros_like(tr.eef)
    names = sorted(tr.objects)
    disp = [float(np.max(np.linalg.norm(tr.objects[k] - tr.objects[k][0], axis=1))) for k in names]
    k = int(np.argmax(disp))
    if disp[k] > MOVED_TOL:
        return np.asarray(tr.objects[names[k]], dtype=float)
    low = tr.eef[int(np.argmin(tr.eef[:, 2]))]
    near = min(names, key=lambda n: float(np.linalg.norm(tr.objects[n][0] - low)))
    return np.repeat(np.asarray(tr.objects[near][:1], dtype=float), len(tr.eef), axis=0)


def euclid_feature(tr: Trajectory) -> np.ndarray:
    n = active_length(tr.eef, tr.grip)
    x = np.concatenate([tr.eef[:n], np.asarray(tr.grip[:n]).reshape(-1, 1)], axis=1)
    return resample(x, RESAMPLE_LEN)


def dtw_feature(tr: Trajectory) -> np.ndarray:
    obj = moved_object_track(tr)
    n = min(active_length(tr.eef, tr.grip), len(obj))
    return resample(np.concatenate([tr.eef[:n], obj[:n]], axis=1), DTW_LEN)


def euclid_distances(a: np.ndarray, bank: np.ndarray) -> np.ndarray:
    """RMS distance of a (L, D) feature to each of (K, L, D)."""
    return np.sqrt(np.mean(np.sum((bank - a[None]) ** 2, axis=2), axis=1))


def dtw_distances(a: np.ndarray, bank: np.ndarray) -> np.ndarray:
    """DTW of a (N, D) sequence against each of (K, M, D), vectorised over K and anti-diagonals;
    the accumulated cost divided by N + M."""
    k, m = bank.shape[0], bank.shape[1]
    n = a.shape[0]
    cost = np.linalg.norm(a[None, :, None, :] - bank[:, None, :, :], axis=3)      # (K, N, M)
    acc = np.full((k, n + 1, m + 1), np.inf)
    acc[:, 0, 0] = 0.0
    for s in range(2, n + m + 1):
        i = np.arange(max(1, s - m), min(n, s - 1) + 1)
        j = s - i
        best = np.minimum(np.minimum(acc[:, i - 1, j], acc[:, i, j - 1]), acc[:, i - 1, j - 1])
        acc[:, i, j] = cost[:, i - 1, j - 1] + best
    return acc[:, n, m] / (n + m)


# ----------------------------------------------------------------------------- trajectories
def record_trajectory(record, drop_settle: bool = True) -> Trajectory:
    """A rollout record's sampled trajectory (its ``traj`` and ``objects_traj`` fields).

    ``drop_settle``: drop the samples taken during the settle steps, so the trajectory starts
    at the state the first policy action is taken from, as a demonstration starts at the
    expert's first action (samples are every ``traj_every`` steps from step 0)."""
    traj = np.asarray([list(r) for r in record["traj"]], dtype=float)
    objs = record.get("objects_traj") if hasattr(record, "get") else record["objects_traj"]
    objs = json.loads(objs) if isinstance(objs, str) else (objs or {})
    objs = {k: np.asarray(v, dtype=float) for k, v in objs.items()}
    start = 0
    if drop_settle:
        every = int(record_field(record, "traj_every", 5) or 5)
        start = min(int(np.ceil(int(record_field(record, "settle_steps", 0) or 0) / every)), max(len(traj) - 1, 0))
    return Trajectory(traj[start:, :3], traj[start:, 3], {k: v[start:] for k, v in objs.items()})


def demo_trajectories(path: str | os.PathLike, every: int = 5, max_demos: int | None = None):
    """[(task, Trajectory)] of a demo file, sampled every ``every`` steps (objects from the
    stored simulator states)."""
    from ..io import as_str, demo_names, load_scene, open_demo_file
    from ..sim.env import ManipulationEnv
    out = []
    with open_demo_file(path) as f:
        task = as_str(f.attrs["task"])
        names = demo_names(f)[:max_demos] if max_demos else demo_names(f)
        adr = None
        for name in names:
            g = f["data"][name]
            scene = load_scene(g)
            if adr is None:
                env = ManipulationEnv(scene, image_size=16, render=False)
                m = env.model
                adr = {o.name: int(m.jnt_qposadr[m.joint(f"{o.name}_joint").id]) for o in scene.objects}
                env.close()
            T = int(g.attrs["num_samples"])
            idx = np.unique(np.r_[np.arange(0, T, every), T - 1])
            states = g["states"][()][idx]
            eef = g["obs/ee_pos"][()][idx].astype(float)
            grip = g["obs/gripper_qpos"][()][idx, 0].astype(float)
            objs = {k: states[:, 1 + a:1 + a + 3].copy() for k, a in adr.items()}
            out.append((task, Trajectory(eef, grip, objs)))
    return out


class DemoBank:
    """Training demonstrations of one suite as NN features (both metrics)."""

    def __init__(self, entries: Sequence[tuple[str, Trajectory]], suite: str | None = None):
        if not entries:
            raise ValueError("DemoBank needs at least one demonstration")
        self.suite = suite
        self.tasks = np.array([t for t, _ in entries])
        self.feats = {"euclid": np.stack([euclid_feature(tr) for _, tr in entries]),
                      "dtw": np.stack([dtw_feature(tr) for _, tr in entries])}
        self._thresholds: dict = {}

    @classmethod
    def from_files(cls, paths: Sequence[str | os.PathLike], every: int = 5, max_per_task: int | None = None,
                   suite: str | None = None) -> "DemoBank":
        entries = []
        for p in paths:
            entries += demo_trajectories(p, every=every, max_demos=max_per_task)
        return cls(entries, suite=suite)

    def distances(self, tr: Trajectory, metric: str = "euclid") -> np.ndarray:
        if metric == "euclid":
            return euclid_distances(euclid_feature(tr), self.feats["euclid"])
        if metric == "dtw":
            return dtw_distances(dtw_feature(tr), self.feats["dtw"])
        raise ValueError(f"unknown metric {metric!r}; known: {METRICS}")

    def nearest(self, tr: Trajectory, metric: str = "euclid") -> tuple[str, float]:
        d = self.distances(tr, metric)
        k = int(np.argmin(d))
        return str(self.tasks[k]), float(d[k])

    def within_task_distances(self, metric: str = "euclid") -> np.ndarray:
        """All pairwise distances between demonstrations of the same task (pooled)."""
        out = []
        feats = self.feats[metric]
        for t in np.unique(self.tasks):
            idx = np.nonzero(self.tasks == t)[0]
            for a in range(len(idx)):
                rest = feats[idx[a + 1:]]
                if len(rest) == 0:
                    continue
                fn = euclid_distances if metric == "euclid" else dtw_distances
                out.append(fn(feats[idx[a]], rest))
        return np.concatenate(out) if out else np.zeros(0)

    def threshold(self, metric: str = "euclid", q: float = THRESHOLD_PERCENTILE) -> float:
        """Collapse threshold tau: the q-th percentile of within-task pairwise distances."""
        key = (metric, q)
        if key not in self._thresholds:
            d = self.within_task_distances(metric)
            if len(d) == 0:
                raise ValueError("the threshold needs at least two demonstrations of one task")
            self._thresholds[key] = float(np.percentile(d, q))
        return self._thresholds[key]
