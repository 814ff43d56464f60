"""ECT data: counterpart construction with replay filtering (paper Eq. ect_two_branch, App. F).

For each original demonstration (s, l, a) and each configured transform T:

1. s' = M_s(s): the transformed scene (objects and fixtures mirrored / shifted, the robot
   base untouched), built as a fresh MuJoCo model;
2. M_a(a): the demo's planned TCP waypoint path, transformed analytically;
3. Replay_{s'}: the same tracking controller (:class:`ectlab.data.expert.PathFollower` on the
   env's IK controller) executes the transformed path in s', rendering fresh observations;
4. keep the replay only if the instruction's goal predicates hold at its terminal state.

The stored counterpart action is what the arm did: ``actions[t, :3]`` is the *achieved*
TCP displacement from step t to t+1 divided by ``POS_SCALE`` (clipped to [-1, 1]); the
rotation and gripper channels are the executed commands. The command itself is kept as
``commanded_actions``. The original branch stores the commanded action (ectlab.data.demos).

Outputs per task: an HDF5 file in the demo layout (each demo carries ``source_file``,
``source_demo``, ``transform`` and the unchanged instruction), a pair-index CSV (one row
per kept five-tuple) and a JSON summary with attempted / kept / failed / raised counts
per transform and the failures' summaries.
"""
from __future__ import annotations

import json
import math
import os
import time
import traceback
from pathlib import Path

import h5py
import numpy as np

from ..io.atomic import atomic_path
from .demos import EpisodeRecorder, write_demo
from ..io import demo_names, load_scene, open_demo_file
from .expert import replay_path
from ..run.progress import Progress
from ..run.job import fault_hold
from ..sim.env import POS_SCALE, ManipulationEnv
from ..tasks.predicates import goal_status
from ..tasks.spec import WORKSPACE_X, WORKSPACE_Y, scene_to_dict
from .transforms import Transform

PAIR_COLUMNS = ("suite", "task", "instruction", "source_file", "source_demo",
                "counterpart_file", "counterpart_demo", "transform")
WORKSPACE_MARGIN = 0.06     # m beyond the spec workspace still accepted for transformed scenes


def in_workspace(scene) -> bool:
    for x in (*scene.fixtures, *scene.objects):
        if not (WORKSPACE_X[0] - WORKSPACE_MARGIN <= x.pos[0] <= WORKSPACE_X[1] + WORKSPACE_MARGIN
                and WORKSPACE_Y[0] - WORKSPACE_MARGIN <= x.pos[1] <= WORKSPACE_Y[1] + WORKSPACE_MARGIN):
            return False
    return True


def scene_invalid_reason(scene, goals=()) -> str | None:
    """Why a transformed scene cannot be a counterpart's initial scene (None if it can):
    the evaluation scenes' validity check (:func:`ectlab.tasks.validity.invalid_reason`:
    fixtures on the table, no overlaps, a cabinet that can be opened, a clear drawer
    path, pushes the arm can reach), except that objects may lie up to
    ``WORKSPACE_MARGIN`` beyond the workspace (shifted families need the room)."""
    from ..tasks.validity import invalid_reason
    if not in_workspace(scene):
        return "transformed scene leaves the workspace"
    reason = invalid_reason(scene, goals)
    if reason is not None and reason.endswith("outside the workspace"):
        return None
    return None if reason is None else f"invalid initial scene: {reason}"


def achieved_actions(rec: EpisodeRecorder, final_pos: np.ndarray) -> np.ndarray:
    """Stored counterpart actions: achieved translation, executed rotation and gripper."""
    cmd = np.stack(rec.actions).astype(np.float64)
    pos = np.concatenate([np.stack(rec.obs["ee_pos"]).astype(np.float64), final_pos[None]], 0)
    out = cmd.copy()
    out[:, :3] = np.clip((pos[1:] - pos[:-1]) / POS_SCALE, -1.0, 1.0)
    return out.astype(np.float32)


MAX_REPLAY_STEPS = 900   # absolute cap on one replay's tracking steps (= the expert's)


def replay_step_cap(source_length: int, factor: float | None, margin: int) -> int:
    """Tracking-step budget of one replay: ceil(factor * source_length) + margin, at most
    :data:`MAX_REPLAY_STEPS` (``factor=None``: the cap itself)."""
    if factor is None:
        return MAX_REPLAY_STEPS
    return int(min(MAX_REPLAY_STEPS, math.ceil(float(factor) * int(source_length)) + int(margin)))


def replay_counterpart(source: h5py.Group, transform: Transform, goals, image_size: int,
                       control_hz: float, physics_dt: float, max_steps: int = 900,
                       env: ManipulationEnv | None = None):
    """Replay one transformed demo. Returns (success, recorder, scene, info).

    ``env`` (optional) is reused when the transformed scene has its structure; the
    replay is identical to one in a freshly built env (``set_scene`` copies the poses of
    a fresh compile), only the renderer's GL context is shared.
    """
    scene = transform.scene(load_scene(source))
    reason = scene_invalid_reason(scene, goals)
    if reason is not None:
        return False, None, scene, {"reason": reason}
    own = env is None or not env.same_structure(scene)
    if own:
        env = ManipulationEnv(scene, image_size, control_hz, physics_dt, render=True)
    else:
        env.set_scene(scene)
    try:
        env.reset()
        rec = EpisodeRecorder(env)
        wps = transform.waypoints(source["path/waypoints"][()])
        steps = replay_path(env, wps, max_steps=max_steps, on_step=rec)
        status = goal_status(env, goals)
        final_pos = env.tcp_pos()
    finally:
        if own:
            env.close()
    info = {"steps": steps, "goal_status": status, "waypoints": wps, "final_pos": final_pos}
    return bool(all(status)), rec, scene, info


def action_discrepancy(src_actions: np.ndarray, cp_actions: np.ndarray, cp_commanded: np.ndarray,
                       transform: Transform) -> dict:
    """Achieved counterpart translation vs the reflected source command (frame-aligned).

    Returns the per-entry absolute differences of the translation channels (on the
    [-1, 1] action scale) and per-frame flags of whether the executed rotation (within
    0.05) and the gripper (exactly) equal the reflected source command.
    """
    n = min(len(src_actions), len(cp_actions))
    refl_t = transform.vector(src_actions[:n, :3])
    refl_r = transform.axial(src_actions[:n, 3:6])
    diff = np.abs(cp_actions[:n, :3] - refl_t)
    rot_eq = np.all(np.abs(cp_commanded[:n, 3:6] - refl_r) <= 0.05, axis=1)
    grip_eq = cp_commanded[:n, 6] == src_actions[:n, 6]
    return {"abs_diff": diff.reshape(-1), "rot_equal": rot_eq, "grip_equal": grip_eq}


def build_counterparts(demo_path: str, out_path: str, pairs_path: str, summary_path: str,
                       transforms: list[Transform], image_size: int, control_hz: float,
                       physics_dt: float, max_sources: int | None = None,
                       step_factor: float | None = 1.5, step_margin: int = 50) -> dict:
    """Construct, replay and filter counterparts of every demo in ``demo_path``.

    A replay is abandoned (and filtered out as failed) after
    ``ceil(step_factor * source length) + step_margin`` control steps, at most
    :data:`MAX_REPLAY_STEPS`; ``step_factor=None`` gives every replay the full cap.  A replay
    that is blocked (e.g. the arm against a fixture) otherwise tracks its stalled waypoint
    until the cap, which dominated the stage's cost.
    """
    t0 = time.time()
    out = Path(out_path)
    out.parent.mkdir(parents=True, exist_ok=True)
    counts = {t.name: {"attempted": 0, "kept": 0, "failed": 0, "raised": 0} for t in transforms}
    failures, pairs, disc = [], [], {t.name: {"abs_diff": [], "rot_equal": [], "grip_equal": []}
                                     for t in transforms}
    support = []     # (transform or "original", mean lateral action over the first 10 steps)
    with open_demo_file(demo_path) as src, atomic_path(out) as tmp, h5py.File(tmp, "w") as dst:
        suite, task = str(src.attrs["suite"]), str(src.attrs["task"])
        instruction = str(src.attrs["instruction"])
        goals = [tuple(g) for g in json.loads(src.attrs["goals"])]
        names = demo_names(src)
        if max_sources is not None:
            names = names[:max_sources]
        data = dst.create_group("data")
        k = 0
        # one env per task, reused across demos and transforms (same structure)
        shared = ManipulationEnv(load_scene(src["data"][names[0]]), image_size, control_hz,
                                 physics_dt, render=True) if names else None
        bar = Progress(f"counterparts {suite}/{task}", total=len(names) * len(transforms), unit="replay")
        replays = 0
        for name in names:
            g = src["data"][name]
            src_actions = g["actions"][()]
            cap = replay_step_cap(len(src_actions), step_factor, step_margin)
            support.append(("original", float(np.mean(src_actions[:10, 1]))))
            for t in bar.wrap(transforms):
                if replays == 1:        # the kill -9 test's point: a replay done, nothing written yet
                    fault_hold("counterparts_replay",
                               f"1 of {len(names) * len(transforms)} replays done, no output written")
                replays += 1
                counts[t.name]["attempted"] += 1
                try:
                    ok, rec, scene, info = replay_counterpart(g, t, goals, image_size, control_hz, physics_dt,
                                                              max_steps=cap, env=shared)
                except Exception as e:  # simulator or controller error: count, keep the summary
                    counts[t.name]["raised"] += 1
                    failures.append({"source_demo": name, "transform": t.name, "kind": "raised",
                                     "error": f"{type(e).__name__}: {e}",
                                     "trace": traceback.format_exc(limit=3)})
                    continue
                if not ok:
                    counts[t.name]["failed"] += 1
                    failures.append({"source_demo": name, "transform": t.name, "kind": "failed",
                                     "reason": info.get("reason", "goal not satisfied"),
                                     "goal_status": info.get("goal_status"), "steps": info.get("steps")})
                    continue
                commanded = np.stack(rec.actions).astype(np.float32)
                actions = achieved_actions(rec, info["final_pos"])
                rec.actions = list(actions)
                cp_name = f"demo_{k}"
                grp = data.create_group(cp_name)
                write_demo(grp, rec, info["waypoints"], {
                    "instruction": instruction, "suite": suite, "task": task,
                    "source_file": os.path.basename(str(demo_path)), "source_demo": name,
                    "transform": t.name, "transform_spec": t.to_json(),
                    "scene": scene.to_json(), "layout": json.dumps(scene_to_dict(scene), sort_keys=True),
                    "goals": json.dumps([list(x) for x in goals]),
                    "seed": int(g.attrs["seed"]),
                })
                grp.create_dataset("commanded_actions", data=commanded)
                counts[t.name]["kept"] += 1
                d = action_discrepancy(src_actions, actions, commanded, t)
                for key in d:
                    disc[t.name][key].append(d[key])
                support.append((t.name, float(np.mean(actions[:10, 1]))))
                pairs.append({"suite": suite, "task": task, "instruction": instruction,
                              "source_file": str(demo_path), "source_demo": name,
                              "counterpart_file": str(out_path), "counterpart_demo": cp_name,
                              "transform": t.name})
                k += 1
                bar.set_postfix(f"kept={k}")
        bar.close()
        if shared is not None:
            shared.close()
        dst.attrs.update({k2: src.attrs[k2] for k2 in ("suite", "task", "instruction", "env_args", "goals")})
        dst.attrs["source_file"] = os.path.basename(str(demo_path))
        dst.attrs["total"] = int(sum(int(data[n].attrs["num_samples"]) for n in data))
        dst.attrs["n_demos"] = k
        dst.attrs["transforms"] = json.dumps([json.loads(t.to_json()) for t in transforms])
    import pandas as pd
    pd.DataFrame(pairs, columns=list(PAIR_COLUMNS)).to_csv(pairs_path, index=False)
    # discrepancy samples of every kept counterpart (rounded), pooled later across tasks
    samples = {n: {"abs_diff": [round(float(x), 4) for x in np.concatenate(v["abs_diff"])] if v["abs_diff"] else [],
                   "rot_equal": [int(x) for x in np.concatenate(v["rot_equal"])] if v["rot_equal"] else [],
                   "grip_equal": [int(x) for x in np.concatenate(v["grip_equal"])] if v["grip_equal"] else []}
               for n, v in disc.items()}
    summary = {"suite": suite, "task": task, "counts": counts, "failures": failures,
               "discrepancy_samples": samples, "conditional_support": support}
    with open(summary_path, "w") as f:
        json.dump(summary, f, indent=1, sort_keys=True)
    return {"suite": suite, "task": task, "counts": counts, "seconds": round(time.time() - t0, 1)}


# ----------------------------------------------------------------------------- summaries
def load_summaries(paths) -> list[dict]:
    out = []
    for p in paths:
        try:
            with open(p) as f:
                out.append(json.load(f))
        except (OSError, json.JSONDecodeError) as e:
            raise RuntimeError(f"counterpart summary unreadable: {p} ({e})") from e
    return out


def yield_table(summaries: list[dict]):
    """Attempted / kept / failed / raised and the yield rate by suite x transform,
    with the action discrepancy of the kept counterparts."""
    import pandas as pd
    acc: dict = {}
    for s in summaries:
        for name, c in s["counts"].items():
            a = acc.setdefault((s["suite"], name), {"attempted": 0, "kept": 0, "failed": 0, "raised": 0,
                                                    "abs_diff": [], "rot_equal": [], "grip_equal": []})
            for k in ("attempted", "kept", "failed", "raised"):
                a[k] += c[k]
            for k, v in s["discrepancy_samples"].get(name, {}).items():
                a[k].extend(v)
    rows = []

    def stat(f, v):
        return round(float(f(v)), 4) if len(v) else float("nan")

    for (suite, name), a in acc.items():
        rows.append({
            "suite": suite, "transform": name, "attempted": a["attempted"], "kept": a["kept"],
            "failed": a["failed"], "raised": a["raised"],
            "yield": round(a["kept"] / a["attempted"], 4) if a["attempted"] else float("nan"),
            "median_abs_translation_diff": stat(np.median, a["abs_diff"]),
            "rotation_equal_frac": stat(np.mean, a["rot_equal"]),
            "gripper_equal_frac": stat(np.mean, a["grip_equal"]),
        })
    order = {"spatial": 0, "object": 1, "goal": 2, "long": 3}
    df = pd.DataFrame(rows)
    if len(df):
        df = df.sort_values(["suite", "transform"], key=lambda c: c.map(order) if c.name == "suite" else c)
    return df.reset_index(drop=True)


def merge_pair_indices(paths):
    import pandas as pd
    frames = []
    for p in paths:
        try:
            frames.append(pd.read_csv(p))
        except (OSError, pd.errors.ParserError, pd.errors.EmptyDataError) as e:
            raise RuntimeError(f"pair index unreadable: {p} ({e})") from e
    df = pd.concat(frames, ignore_index=True) if frames else pd.DataFrame(columns=list(PAIR_COLUMNS))
    return df[list(PAIR_COLUMNS)]
