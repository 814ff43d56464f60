"""The swap-and-shift stress probe: its episodes and the choice each rollout made.

App. C.3, Table object_stress_test: :func:`make_stress_episodes` swaps the
instruction-named object with another object, which then occupies the named object's
source-bound slot, and shifts that object by 10 cm; the instruction is unchanged.
:func:`stress_outcomes` records which object the policy goes for: the first object it grasps
(``record["first_grasp_object"]``; for records without choice events, the object nearest the
gripper at its first close).
"""
from __future__ import annotations

from typing import Sequence

import numpy as np

from ..seeding import derive_seed
from ..tasks.suites import get_task
from .cells import Episode, base_scene, initial_state, invalid_reason, with_pos
from .trajectories import record_field

STRESS_SHIFT = 0.10
STRESS_CHOICES = ("slot_object", "named_object", "other_object", "no_grasp")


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
    obj = record_field(record, key)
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
