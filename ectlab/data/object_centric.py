"""Object-centric ECT counterparts: the named object moves, the fixtures stay (issue 38).

The paper's mirrors move fixtures and objects together, so a counterpart differs from its
source by one rigid cue (left/right, front/back) that any fixture shows: a policy can pick
its branch from that cue and still never look at the named object. This construction,
MimicGen-style (Mandlekar et al. 2023: object-centric segments transformed by the object's
pose, replayed, kept if they succeed), holds every fixture where the source demo had it and
moves the instruction's named object instead:

1. ``s'``: the named object is drawn at a new place on the table, at least
   ``min_shift`` from where the source demo found it (the Swap cell's own bar for a changed
   requirement, :data:`ectlab.eval.cells.swap.SWAP_MIN_CHANGE`) and at least ``keep_away``
   from the nominal position of every *other* entity of the task (where a Swap could put
   it: the counterparts never contain the named object in another item's slot). With
   ``others="shuffle"`` the other objects are redrawn as well (anywhere valid, the named
   object's own slot included), so the instruction's object has to be told apart by its
   look, not by where objects usually stand.
2. ``M_a``: the pick segment of the source's waypoint path (approach, descend, close,
   lift) is translated by the named object's displacement; the place segment stays
   fixture-relative, i.e. unchanged; the carry between them is the follower's straight
   line at carry height.
3. ``Replay_{s'}``: the same tracking controller replays the path in ``s'``
   (:func:`ectlab.data.counterparts.replay_counterpart`), and the counterpart is kept only
   if the instruction's goals hold at the end.

Same instruction, distinguishable scenes (the object is elsewhere in the image), different
valid actions: the paper's principle (Sec. 5.1), with the layout cue removed. Applies to
single-stage pick-and-place tasks (goal ``on`` / ``in``); tasks whose goal is a drawer or a
push have no object-relative pick segment and get no counterparts (reported as not
applicable).
"""
from __future__ import annotations

import json
import os
import time
import traceback
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np

from ..io import demo_names, load_scene, open_demo_file
from ..io.atomic import atomic_path
from ..run.progress import Progress
from ..seeding import derive_seed
from ..sim.env import ManipulationEnv
from ..sim.scene import Scene
from ..tasks.spec import scene_to_dict
from ..tasks.validity import with_pos
from .demos import write_demo
from .expert import GRIPPER_CLOSED

OTHERS = ("fixed", "shuffle")
#: Where a moved object may be drawn (m): the reachable table region the Swap cell's
#: relocation draws from (ectlab.eval.cells.swap._relocate).
DRAW_X = (-0.25, 0.22)
DRAW_Y = (-0.28, 0.28)
PICK_MATCH = 0.03   # m: the source's grasp waypoint must lie this close to the named object


@dataclass(frozen=True)
class ObjectCentric:
    """One object-centric construction (a config entry ``counterparts.object_centric``)."""
    name: str
    copies: int = 2                 # counterparts attempted per source demo
    min_shift: float = 0.08         # m, from the named object's source position
    keep_away: float = 0.06         # m, from every other entity's nominal position
    others: str = "fixed"           # "fixed" | "shuffle": the other objects stay / are redrawn
    max_draws: int = 200            # scene draws per copy before the copy counts as failed

    def __post_init__(self):
        if self.others not in OTHERS:
            raise ValueError(f"construction {self.name!r}: others must be one of {OTHERS}, got {self.others!r}")
        if self.copies < 1 or self.min_shift < 0 or self.keep_away < 0:
            raise ValueError(f"construction {self.name!r}: copies >= 1, min_shift >= 0, keep_away >= 0")

    @staticmethod
    def from_dict(d: dict) -> "ObjectCentric":
        known = {"name", "copies", "min_shift", "keep_away", "others", "max_draws"}
        unknown = set(d) - known
        if unknown:
            raise ValueError(f"construction {d.get('name', '?')!r}: unknown field(s) {sorted(unknown)}")
        return ObjectCentric(**{k: d[k] for k in known if k in d})

    def to_json(self) -> str:
        return json.dumps({"name": self.name, "kind": "object_centric", "copies": self.copies,
                           "min_shift": self.min_shift, "keep_away": self.keep_away, "others": self.others},
                          sort_keys=True)


def named_object(goals) -> str | None:
    """The object whose pick the construction moves: the goal object of a single-stage
    ``on`` / ``in`` task; None where the construction does not apply."""
    goals = [tuple(g) for g in goals]
    if len(goals) != 1 or goals[0][0] not in ("on", "in"):
        return None
    return str(goals[0][1])


def pick_segment(waypoints: np.ndarray) -> slice:
    """The pick segment of a single-stage pick-and-place path (K, 12): every waypoint up to
    the first closed-gripper one (the grasp) and the lift right after it."""
    closed = np.flatnonzero(np.asarray(waypoints)[:, 7] == GRIPPER_CLOSED)
    if not len(closed) or closed[0] + 1 >= len(waypoints):
        raise ValueError("path has no grasp followed by a lift")
    return slice(0, int(closed[0]) + 2)


class Placement:
    """One drawn counterpart scene and the matching path map (the ``transform`` argument of
    :func:`ectlab.data.counterparts.replay_counterpart`: ``scene`` and ``waypoints``)."""

    def __init__(self, construction: ObjectCentric, scene: Scene, obj: str, delta: np.ndarray):
        self.name = construction.name
        self.construction = construction
        self._scene = scene
        self.obj = obj
        self.delta = np.asarray(delta, dtype=float)

    def scene(self, source_scene: Scene) -> Scene:
        del source_scene
        return self._scene

    def waypoints(self, wps: np.ndarray) -> np.ndarray:
        out = np.array(wps, dtype=float, copy=True)
        seg = pick_segment(out)
        out[seg, 0:2] += self.delta[None, :]
        return out

    def to_json(self) -> str:
        d = json.loads(self.construction.to_json())
        d.update(object=self.obj, delta=[round(float(v), 5) for v in self.delta])
        return json.dumps(d, sort_keys=True)


def _spatial_ok(spec, scene: Scene, obj: str) -> bool:
    """Spatial: the instruction's relation must still pick ``obj`` (the bowls look alike)
    by the Swap cell's margin."""
    if spec.suite != "spatial":
        return True
    from ..eval.cells.swap import SPATIAL_MARGIN, referent_goals
    goals, margin = referent_goals(spec, scene)
    return goals[0][1] == obj and margin >= SPATIAL_MARGIN


def draw_scene(construction: ObjectCentric, spec, source: Scene, goals, rng: np.random.Generator):
    """A counterpart scene for ``source`` (None if ``max_draws`` draws found none):
    ``(scene, named object, displacement)``."""
    from .counterparts import scene_invalid_reason
    obj = named_object(goals)
    if obj is None:
        return None
    src = np.asarray(source.object(obj).pos, dtype=float)
    nominal = [np.asarray(x.pos, dtype=float) for x in (*spec.fixtures, *spec.objects) if x.name != obj]
    others = [o.name for o in source.objects if o.name != obj]
    for _ in range(construction.max_draws):
        p = np.array([rng.uniform(*DRAW_X), rng.uniform(*DRAW_Y)])
        if np.linalg.norm(p - src) < construction.min_shift:
            continue
        if any(np.linalg.norm(p - q) < construction.keep_away for q in nominal):
            continue
        moves = {obj: (float(p[0]), float(p[1]))}
        if construction.others == "shuffle":
            for n in others:
                moves[n] = (float(rng.uniform(*DRAW_X)), float(rng.uniform(*DRAW_Y)))
        scene = with_pos(source, moves)
        if scene_invalid_reason(scene, goals) is not None or not _spatial_ok(spec, scene, obj):
            continue
        return scene, obj, p - src
    return None


def build_object_counterparts(demo_path: str, out_path: str, pairs_path: str, summary_path: str,
                              constructions: list[ObjectCentric], image_size: int, control_hz: float,
                              physics_dt: float, seed: int, max_sources: int | None = None,
                              step_factor: float | None = 1.5, step_margin: int = 50) -> dict:
    """Construct, replay and filter the object-centric counterparts of every demo in
    ``demo_path`` (outputs as :func:`ectlab.data.counterparts.build_counterparts`: an HDF5 in
    the demo layout, a pair-index CSV, a JSON summary with per-construction counts). Each
    (demo, construction, copy) draws its scene from its own seeded generator, so the files do
    not depend on the order or number of other demos."""
    import pandas as pd

    from ..tasks.suites import get_task
    from .counterparts import PAIR_COLUMNS, achieved_actions, replay_counterpart, replay_step_cap
    t0 = time.time()
    Path(out_path).parent.mkdir(parents=True, exist_ok=True)
    counts = {c.name: {"attempted": 0, "kept": 0, "failed": 0, "raised": 0, "no_scene": 0} for c in constructions}
    failures, pairs, shifts = [], [], {c.name: [] for c in constructions}
    with open_demo_file(demo_path) as src, atomic_path(Path(out_path)) as tmp, h5py.File(tmp, "w") as dst:
        suite, task = str(src.attrs["suite"]), str(src.attrs["task"])
        instruction = str(src.attrs["instruction"])
        goals = [tuple(g) for g in json.loads(src.attrs["goals"])]
        spec = get_task(suite, task)
        applies = named_object(goals) is not None
        names = demo_names(src) if applies else []
        if max_sources is not None:
            names = names[:max_sources]
        data = dst.create_group("data")
        shared = (ManipulationEnv(load_scene(src["data"][names[0]]), image_size, control_hz, physics_dt,
                                  render=True) if names else None)
        bar = Progress(f"object counterparts {suite}/{task}",
                       total=len(names) * sum(c.copies for c in constructions), unit="replay")
        k = 0
        for name in names:
            g = src["data"][name]
            cap = replay_step_cap(len(g["actions"]), step_factor, step_margin)
            source_scene = load_scene(g)
            for c in constructions:
                for copy in range(c.copies):
                    bar.update(1)
                    counts[c.name]["attempted"] += 1
                    rng = np.random.default_rng(derive_seed(seed, "object_counterparts", suite, task, name,
                                                            c.name, copy))
                    drawn = draw_scene(c, spec, source_scene, goals, rng)
                    if drawn is None:
                        counts[c.name]["no_scene"] += 1
                        counts[c.name]["failed"] += 1
                        failures.append({"source_demo": name, "transform": c.name, "kind": "no_scene"})
                        continue
                    scene, obj, delta = drawn
                    place = Placement(c, scene, obj, delta)
                    try:
                        wps = g["path/waypoints"][()]
                        grasp = wps[pick_segment(wps)][-2, :2]
                        if np.linalg.norm(grasp - np.asarray(source_scene.object(obj).pos)) > PICK_MATCH:
                            raise ValueError(f"grasp waypoint {grasp} is not at {obj}")
                        ok, rec, scene, info = replay_counterpart(g, place, goals, image_size, control_hz,
                                                                  physics_dt, max_steps=cap, env=shared)
                    except Exception as e:  # simulator or controller error: count, keep the summary
                        counts[c.name]["raised"] += 1
                        failures.append({"source_demo": name, "transform": c.name, "kind": "raised",
                                         "error": f"{type(e).__name__}: {e}",
                                         "trace": traceback.format_exc(limit=3)})
                        continue
                    if not ok:
                        counts[c.name]["failed"] += 1
                        failures.append({"source_demo": name, "transform": c.name, "kind": "failed",
                                         "reason": info.get("reason", "goal not satisfied"),
                                         "goal_status": info.get("goal_status"), "steps": info.get("steps")})
                        continue
                    commanded = np.stack(rec.actions).astype(np.float32)
                    rec.actions = list(achieved_actions(rec, info["final_pos"]))
                    cp_name = f"demo_{k}"
                    grp = data.create_group(cp_name)
                    write_demo(grp, rec, info["waypoints"], {
                        "instruction": instruction, "suite": suite, "task": task,
                        "source_file": os.path.basename(str(demo_path)), "source_demo": name,
                        "transform": c.name, "transform_spec": place.to_json(),
                        "scene": scene.to_json(), "layout": json.dumps(scene_to_dict(scene), sort_keys=True),
                        "goals": json.dumps([list(x) for x in goals]), "seed": int(g.attrs["seed"]),
                    })
                    grp.create_dataset("commanded_actions", data=commanded)
                    counts[c.name]["kept"] += 1
                    shifts[c.name].append(round(float(np.linalg.norm(delta)), 4))
                    pairs.append({"suite": suite, "task": task, "instruction": instruction,
                                  "source_file": str(demo_path), "source_demo": name,
                                  "counterpart_file": str(out_path), "counterpart_demo": cp_name,
                                  "transform": c.name})
                    k += 1
        bar.close()
        if shared is not None:
            shared.close()
        dst.attrs.update({k2: src.attrs[k2] for k2 in ("suite", "task", "instruction", "env_args", "goals")})
        dst.attrs["source_file"] = os.path.basename(str(demo_path))
        dst.attrs["total"] = int(sum(int(data[n].attrs["num_samples"]) for n in data))
        dst.attrs["n_demos"] = k
        dst.attrs["transforms"] = json.dumps([json.loads(c.to_json()) for c in constructions])
    pd.DataFrame(pairs, columns=list(PAIR_COLUMNS)).to_csv(pairs_path, index=False)
    summary = {"suite": suite, "task": task, "applicable": applies, "counts": counts, "failures": failures,
               "discrepancy_samples": {}, "conditional_support": [], "shifts": shifts}
    with open(summary_path, "w") as f:
        json.dump(summary, f, indent=1, sort_keys=True)
    return {"suite": suite, "task": task, "applicable": applies, "counts": counts,
            "seconds": round(time.time() - t0, 1)}
