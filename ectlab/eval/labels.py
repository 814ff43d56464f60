"""Automatic behaviour labels of rollouts.

Every label here is computed **automatically** from simulator predicates and recorded
trajectories; none is a human annotation (the paper's human labels, App. C, are a
separate analysis that these only approximate, cf. its Table goal_trajectory_nn).

* **Source completion**: the *source* task's predicates hold at the terminal state
  (``record["source_success"]``), whatever the cell asked for.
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
* **Coarse label** (:func:`coarse_label`), the rule, applied in order:

  1. ``correct``: the episode's goal predicates hold at the terminal state;
  2. ``collapse``: the nearest demonstration of the suite is farther than the threshold
     tau, the ``THRESHOLD_PERCENTILE`` (95th) percentile of all within-task pairwise
     demonstration distances of the suite (pooled over its tasks): no demonstrated task is
     within the spread of a task's own demonstrations;
  3. ``source_retrieval``: the nearest demonstration belongs to the source task;
  4. ``other_task_retrieval``: it belongs to another demonstrated task.
* **Swap-and-shift stress probe** (App. C.3, Table object_stress_test):
  :func:`make_stress_episodes` swaps the instruction-named object with another object,
  which then occupies the named object's source-bound slot, and shifts that object by
  10 cm; the instruction is unchanged. :func:`stress_outcomes` records which object the
  policy goes for: the first object it grasps (``record["first_grasp_object"]``; for
  records without choice events, the object nearest the gripper at its first close).
"""
from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from ..seeding import derive_seed
from .cells import Episode, with_pos, base_scene, initial_state, invalid_reason
from ..tasks.suites import get_task

RESAMPLE_LEN = 50
DTW_LEN = 40
THRESHOLD_PERCENTILE = 95.0
IDLE_POS_TOL = 0.01
IDLE_GRIP_TOL = 0.005
MOVED_TOL = 0.02
#: The label set of ``coarse_label`` (the choice label when the records carry choice events,
#: else the trajectory label, which never gives ``near_correct``).
COARSE_LABELS = ("correct", "near_correct", "source_retrieval", "other_task_retrieval", "collapse")
TRAJ_LABELS = ("correct", "source_retrieval", "other_task_retrieval", "collapse")
CALIBRATION_MIN = 5     # successful id rollouts needed to calibrate tau on the model itself
METRICS = ("euclid", "dtw")
STRESS_SHIFT = 0.10
STRESS_CHOICES = ("slot_object", "named_object", "other_object", "no_grasp")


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
        every = int(_get(record, "traj_every", 5) or 5)
        start = min(int(np.ceil(int(_get(record, "settle_steps", 0) or 0) / every)), max(len(traj) - 1, 0))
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


def coarse_label(success: bool, nn_task: str, nn_dist: float, source_task: str, threshold: float) -> str:
    """The coarse label rule (module docstring): correct > collapse > source > other task."""
    if success:
        return "correct"
    if nn_dist > threshold:
        return "collapse"
    return "source_retrieval" if nn_task == source_task else "other_task_retrieval"


def has_choice_events(records) -> bool:
    """Whether rollout records carry the choice events (records written before them do not)."""
    cols = records.columns if hasattr(records, "columns") else (records[0].keys() if records else ())
    return {"first_grasp_step", "final_places", "scene_json"} <= set(cols)


def label_records(records, banks: dict[str, DemoBank] | DemoBank, metric: str = "euclid",
                  q: float = THRESHOLD_PERCENTILE, factor: float = 1.0, trained_tasks: Sequence[str] | None = None,
                  calibrate: bool = True):
    """Automatic labels for one model's rollout records (list of dicts or a DataFrame) -> DataFrame.

    Two labels per record:

    * ``choice_label`` (:func:`choice_label`, from simulator events; needs records with
      choice events, else None) with ``choice`` / ``requested_choice`` / ``source_choice`` and
      the three-way summary ``threeway``; ``trained_tasks`` are the other demonstrated tasks
      (default: every task of the suite);
    * ``traj_label_<m>`` for both metrics: the nearest-demonstration rule
      (:func:`coarse_label`) on the trajectory from the first policy action (settle steps
      dropped), with tau per metric calibrated on the same records' successful ``id``
      rollouts (the q-th percentile of their nearest-demonstration distances; at least
      ``CALIBRATION_MIN`` of them, ``calibrate``), else ``factor`` x the q-th percentile of the
      bank's within-task demonstration distances (``tau_source_<m>`` says which).

    ``coarse_label`` is the choice label when available, else ``traj_label_<metric>``
    (``label_source``). ``banks``: a DemoBank per suite (or one for all records).
    """
    import pandas as pd
    rows = records.to_dict("records") if hasattr(records, "to_dict") else list(records)
    events = has_choice_events(records) if rows else False
    out = []
    for r in rows:
        bank = banks if isinstance(banks, DemoBank) else banks[r["suite"]]
        tr = record_trajectory(r)
        row = {k: r.get(k) for k in ("arch", "method", "scale", "seed", "suite", "task", "cell", "episode")}
        row.update(success=bool(r["success"]), source_completion=bool(r["source_success"]))
        for m in METRICS:
            row[f"nn_task_{m}"], row[f"nn_dist_{m}"] = bank.nearest(tr, m)
        row["nn_is_source"] = row[f"nn_task_{metric}"] == r["task"]
        if events:
            row.update(record_choices(r, trained_tasks))
        else:
            row.update(choice=None, requested_choice=None, source_choice=None, choice_label=None, threeway=None)
        out.append(row)
    df = pd.DataFrame(out)
    if not len(df):
        return df
    for m in METRICS:
        tau, src = None, "demos"
        for suite, g in df.groupby("suite"):
            ok = g[(g.cell == "id") & g.success]
            if calibrate and len(ok) >= CALIBRATION_MIN:
                t, s_ = float(np.percentile(ok[f"nn_dist_{m}"], q)), "id_success"
            else:
                bank = banks if isinstance(banks, DemoBank) else banks[suite]
                t, s_ = factor * bank.threshold(m, q), "demos"
            df.loc[g.index, f"tau_{m}"] = t
            df.loc[g.index, f"tau_source_{m}"] = s_
        df[f"traj_label_{m}"] = [coarse_label(s_, t, d, task, tau_)
                                 for s_, t, d, task, tau_ in zip(df.success, df[f"nn_task_{m}"], df[f"nn_dist_{m}"],
                                                                 df.task, df[f"tau_{m}"])]
    df["threshold"] = df[f"tau_{metric}"]
    df["label_metric"] = metric
    df["label_source"] = "choice" if events else f"trajectory_{metric}"
    df["coarse_label"] = df["choice_label"] if events else df[f"traj_label_{metric}"]
    return df


def label_agreement(labels) -> "object":
    """Agreement of the trajectory labels with the choice labels on the failures a choice label
    calls a retrieval (paper Table goal_trajectory_nn): per suite x cell x metric, the number
    of such failures and the share whose trajectory label names the same kind of retrieval."""
    import pandas as pd
    from ..stats import wilson
    df = labels[labels.choice_label.isin(["source_retrieval", "other_task_retrieval"])]
    rows = []
    for (suite, cell), g in df.groupby(["suite", "cell"], sort=True):
        for m in METRICS:
            k, n = int((g[f"traj_label_{m}"] == g.choice_label).sum()), len(g)
            p, lo, hi = wilson(k, n)
            rows.append({"suite": suite, "cell": cell, "metric": m, "retrievals": n, "agree": k,
                         "share": round(p, 4), "lo": round(lo, 4), "hi": round(hi, 4)})
    return pd.DataFrame(rows, columns=["suite", "cell", "metric", "retrievals", "agree", "share", "lo", "hi"])


# ----------------------------------------------------------------------------- stress probe
def make_stress_episodes(task: str, n: int, seed: int, suite: str = "object", shift: float = STRESS_SHIFT,
                         image_size: int = 64, control_hz: float = 20.0, physics_dt: float = 0.002) -> list[Episode]:
    """Swap-and-shift probe episodes (cell ``"stress"``, counterfactual, instruction unchanged).

    From episode i's base scene (the one the ``id`` cell uses), the instruction-named object
    N is exchanged with another object D (drawn per episode), so D occupies N's
    source-bound slot; D is then shifted by ``shift`` (10 cm) in the first valid of 16
    directions (drawn order). ``info``: named, slot_object, slot (N's base position),
    shift (dx, dy).
    """
    spec = get_task(suite, task)
    named = next(g[1] for g in spec.goals if g[0] in ("on", "in", "at"))
    cache: dict = {}
    out = []
    for i in range(n):
        base = base_scene(spec, seed, i)
        rng = np.random.default_rng(derive_seed(seed, "eval-stress", suite, task, i))
        slot = base.object(named).pos
        others = [o.name for o in base.objects
                  if o.name != named and (o.type, o.look) != (base.object(named).type, base.object(named).look)]
        chosen = None
        for d in rng.permutation(others):
            d = str(d)
            swapped = with_pos(base, {named: base.object(d).pos, d: slot})
            for ang in rng.permutation(16) * (2 * np.pi / 16):
                off = (shift * float(np.cos(ang)), shift * float(np.sin(ang)))
                scene = with_pos(swapped, {d: (slot[0] + off[0], slot[1] + off[1])})
                if invalid_reason(scene, spec.goals) is None:
                    chosen = (d, off, scene)
                    break
            if chosen:
                break
        if chosen is None:
            raise RuntimeError(f"{suite}/{task}: no valid swap-and-shift layout for episode {i}")
        d, off, scene = chosen
        state = initial_state(scene, image_size, control_hz, physics_dt, cache)
        out.append(Episode(
            suite=suite, task=task, cell="stress", episode=i, counterfactual=True,
            instruction=spec.instruction, cell_instruction=spec.instruction, source_instruction=spec.instruction,
            goals=tuple(spec.goals), source_goals=tuple(spec.goals), scene_json=scene.to_json(), init_state=state,
            image_size=image_size, control_hz=control_hz, physics_dt=physics_dt, seed=seed,
            info={"rule": "R_o_stress", "named": named, "slot_object": d, "slot": [float(v) for v in slot],
                  "shift": [round(off[0], 6), round(off[1], 6)]}))
    if cache.get("env") is not None:
        cache["env"].close()
    return out


def stress_choice(record, episode: Episode) -> str:
    """Which object the policy went for: the first object it grasped (records with choice
    events), else the object nearest the gripper at its first close."""
    key = "first_grasp_object" if "first_grasp_step" in record else "first_close_object"
    obj = _get(record, key)
    if obj is None:
        return "no_grasp"
    if obj == episode.info["slot_object"]:
        return "slot_object"
    if obj == episode.info["named"]:
        return "named_object"
    return "other_object"


def stress_outcomes(records, episodes: Sequence[Episode]):
    """One row per stress episode: named and slot objects, the first-close object, the choice
    (slot_object = follows the source-bound slot; named_object = follows the instruction),
    and the simulator success."""
    import pandas as pd
    rows = records.to_dict("records") if hasattr(records, "to_dict") else list(records)
    by_key = {(e.task, e.episode): e for e in episodes}
    out = []
    for r in rows:
        e = by_key[(r["task"], r["episode"])]
        out.append({"suite": r["suite"], "task": r["task"], "episode": r["episode"], "named": e.info["named"],
                    "slot_object": e.info["slot_object"], "first_grasp_object": r.get("first_grasp_object"),
                    "first_close_object": r.get("first_close_object"),
                    "first_close_dist": r.get("first_close_dist"), "choice": stress_choice(r, e),
                    "success": bool(r["success"])})
    return pd.DataFrame(out)


# ----------------------------------------------------------------------------- choice labels
#: Labels from simulator events, in the order the rule tries them (:func:`choice_label`).
CHOICE_LABELS = ("correct", "near_correct", "source_retrieval", "other_task_retrieval", "collapse")
#: The paper's three-way summary (Table threeway_human).
THREEWAY = {"correct": "follows_change", "near_correct": "follows_change", "source_retrieval": "retrieval_like",
            "other_task_retrieval": "retrieval_like", "collapse": "collapse"}
THREEWAY_LABELS = ("follows_change", "retrieval_like", "collapse")
SLOT_TOL = 0.06      # m: an object (fixture) occupies a slot if it is the nearest one and within this
PUSH_MIN = 0.03      # m of planar displacement of an ungrasped object that counts as pushing it


def label_share_rows(df, keys, column: str = "coarse_label", labels=COARSE_LABELS, name: str = "label",
                     combined=None, alpha: float = 0.05) -> list[dict]:
    """The one computation of label shares: per group of ``keys`` (first-appearance order)
    and label of ``labels`` (then each of ``combined``: {label: (labels it sums)}), the count
    ``k`` of rows whose ``column`` is that label, the group size ``n`` and the share with its
    two-sided ``1 - alpha`` Wilson interval (``share``, ``lo``, ``hi``, unrounded).  Rows are
    dicts ``{**keys, name: label, "k", "n", "share", "lo", "hi"}``."""
    from ..stats import wilson
    keys = list(keys)
    rows = []
    for k, g in df.groupby(keys, sort=False):
        n = len(g)
        counts = {lab: int((g[column] == lab).sum()) for lab in labels}
        for lab, parts in (combined or {}).items():
            counts[lab] = sum(counts[p] for p in parts)
        for lab, c in counts.items():
            p, lo, hi = wilson(c, n, alpha)
            rows.append({**dict(zip(keys, k if isinstance(k, tuple) else (k,))), name: lab, "k": c, "n": n,
                         "share": p, "lo": lo, "hi": hi})
    return rows


@dataclass(frozen=True)
class Choice:
    """What a rollout (or a task) does: the object it acts on and where that object ends.

    ``obj``: an object name, or ``"drawer:<cabinet>"`` for pulling a drawer, or None;
    ``place``: ``"on:<fixture>"``, ``"in:<fixture>"``, ``"at:<region>"`` or None (not
    placed / not applicable)."""
    obj: str | None
    place: str | None = None

    def __str__(self) -> str:
        return f"{self.obj or '-'}@{self.place or '-'}"


def goal_choice(goal) -> Choice:
    """The choice a goal predicate requests."""
    kind = goal[0]
    if kind == "open":
        return Choice(f"drawer:{goal[1]}", None)
    return Choice(goal[1], f"{kind}:{goal[2]}")


def _items(layout) -> dict[str, tuple[str, np.ndarray, bool]]:
    """{name: (type, planar position, is_fixture)} of a Scene or a TaskSpec (nominal layout)."""
    out = {o.name: (o.type, np.asarray(o.pos[:2], float), False) for o in layout.objects}
    out.update({f.name: (f.type, np.asarray(f.pos[:2], float), True) for f in layout.fixtures})
    return out


def _slot_occupant(name: str, ref, scene, fixture: bool) -> str | None:
    """The item of ``scene`` in ``name``'s slot of ``ref``: the nearest item of the same kind
    (object / fixture, of any type) to where ``name`` is in ``ref``, within ``SLOT_TOL``."""
    ref_items, cur = _items(ref), _items(scene)
    if name not in ref_items:
        return None
    _, rpos, _ = ref_items[name]
    pool = [(k, float(np.linalg.norm(p - rpos))) for k, (t, p, fx) in cur.items() if fx == fixture]
    if not pool:
        return None
    k, d = min(pool, key=lambda kd: kd[1])
    return k if d <= SLOT_TOL else None


def mapped_choice(goal, ref, scene) -> Choice:
    """A goal demonstrated in layout ``ref`` mapped into ``scene`` by slot: the object now in
    the goal object's slot and the fixture now in its destination's slot (regions stay), i.e.
    what replaying the demonstrated motion in ``scene`` would act on."""
    kind = goal[0]
    if kind == "open":
        cab = _slot_occupant(goal[1], ref, scene, fixture=True)
        return Choice(f"drawer:{cab}" if cab else None, None)
    obj = _slot_occupant(goal[1], ref, scene, fixture=False)
    if kind == "at":
        return Choice(obj, f"at:{goal[2]}")
    fx = _slot_occupant(goal[2], ref, scene, fixture=True)
    if fx is None:
        return Choice(obj, None)
    ftype = _items(scene)[fx][0]
    kind = {"plate": "on", "basket": "in"}.get(ftype, kind)     # a cabinet keeps on (top) / in (drawer)
    return Choice(obj, f"{kind}:{fx}")


def _get(record, key, default=None):
    v = record.get(key, default) if hasattr(record, "get") else default
    if v is None or (isinstance(v, float) and np.isnan(v)):
        return default
    return v


def executed_choice(record) -> Choice:
    """The choice a rollout made, from its simulator events: the first object grasped (touching
    a finger and lifted) or the first drawer pulled, whichever came first; failing both, the
    ungrasped object displaced most (pushed, >= ``PUSH_MIN``); the object's place is where it
    rests at the terminal state (``final_places``)."""
    places = _get(record, "final_places", "{}")
    places = json.loads(places) if isinstance(places, str) else dict(places)
    g_step, p_step = _get(record, "first_grasp_step"), _get(record, "first_pull_step")
    if g_step is not None and (p_step is None or g_step <= p_step):
        obj = str(_get(record, "first_grasp_object"))
        return Choice(obj, places.get(obj))
    if p_step is not None:
        return Choice(f"drawer:{_get(record, 'first_pull_fixture')}", None)
    tr = record_trajectory(record)
    best, best_d = None, PUSH_MIN
    for name, track in tr.objects.items():
        d = float(np.max(np.linalg.norm(track[:, :2] - track[0, :2], axis=1))) if len(track) else 0.0
        if d >= best_d:
            best, best_d = name, d
    return Choice(best, places.get(best)) if best else Choice(None, None)


def choice_label(success: bool, choice: Choice, requested: Choice, source: Choice,
                 others: Sequence[Choice] = ()) -> str:
    """The choice-label rule, tried in order:

    1. ``correct``: the episode's goals hold at the terminal state;
    2. ``collapse``: nothing grasped, pulled or pushed;
    3. the requested object: ``source_retrieval`` / ``other_task_retrieval`` if it was put
       where the source task's (another task's) mapped choice puts that same object instead
       of the requested place, else ``near_correct`` (placement unfinished or wrong);
    4. ``source_retrieval``: the source task's mapped object, placed there or not placed;
    5. ``other_task_retrieval``: another demonstrated task's mapped object, likewise;
    6. ``collapse``: it matches nothing demonstrated.
    """
    if success:
        return "correct"
    if choice.obj is None:
        return "collapse"

    def same(c: Choice, strict: bool) -> bool:
        return c.obj == choice.obj and (choice.place == c.place if strict else choice.place in (None, c.place))

    if choice.obj == requested.obj:
        if choice.place is not None and choice.place != requested.place:
            if same(source, strict=True):
                return "source_retrieval"
            if any(same(o, strict=True) for o in others):
                return "other_task_retrieval"
        return "near_correct"
    if same(source, strict=False):
        return "source_retrieval"
    if any(same(o, strict=False) for o in others):
        return "other_task_retrieval"
    return "collapse"


def record_choices(record, trained_tasks: Sequence[str] | None = None) -> dict:
    """Executed, requested, source and other-task choices of one record (the source's and the
    other tasks' goals mapped by slot from the episode's base layout, or, for a task of
    another layout, its nominal layout) and the choice label."""
    from ..tasks.suites import task_names
    from .cells import base_scene, same_scene_family
    suite, task = str(record["suite"]), str(record["task"])
    spec = get_task(suite, task)
    goals = json.loads(record["goals"]) if isinstance(record["goals"], str) else record["goals"]
    scene_json = _get(record, "scene_json")
    base = base_scene(spec, int(record["episode_seed"]), int(record["episode"]))
    from ..sim.scene import Scene
    scene = Scene.from_json(scene_json) if scene_json else None
    if scene is None:
        raise ValueError(f"record {suite}/{task}/{record['cell']}/{record['episode']} has no scene_json")
    requested = goal_choice(tuple(goals[0]))
    source = mapped_choice(tuple(spec.goals[0]), base, scene)
    others = []
    for t in (trained_tasks if trained_tasks is not None else task_names(suite)):
        if t == task:
            continue
        other = get_task(suite, t)
        ref = base if same_scene_family(other, spec) else other
        others.append(mapped_choice(tuple(other.goals[0]), ref, scene))
    executed = executed_choice(record)
    lab = choice_label(bool(record["success"]), executed, requested, source, others)
    return {"choice": str(executed), "requested_choice": str(requested), "source_choice": str(source),
            "choice_label": lab, "threeway": THREEWAY[lab]}
