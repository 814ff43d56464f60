"""Choice labels: what a rollout acted on, from its simulator events, against what the
instruction requested and what the source task and the other demonstrated tasks would do in
the same scene (mapped by slot); the rule is :func:`choice_label`."""
from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from ..tasks.suites import get_task
from .trajectories import record_field, record_trajectory

#: Labels from simulator events, in the order the rule tries them (:func:`choice_label`).
CHOICE_LABELS = ("correct", "near_correct", "source_retrieval", "other_task_retrieval", "collapse")
#: The paper's three-way summary (Table threeway_human).
THREEWAY = {"correct": "follows_change", "near_correct": "follows_change", "source_retrieval": "retrieval_like",
            "other_task_retrieval": "retrieval_like", "collapse": "collapse"}
THREEWAY_LABELS = ("follows_change", "retrieval_like", "collapse")
SLOT_TOL = 0.06      # m: an object (fixture) occupies a slot if it is the nearest one and within this
PUSH_MIN = 0.03      # m of planar displacement of an ungrasped object that counts as pushing it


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


def executed_choice(record) -> Choice:
    """The choice a rollout made, from its simulator events: the first object grasped (touching
    a finger and lifted) or the first drawer pulled, whichever came first; failing both, the
    ungrasped object displaced most (pushed, >= ``PUSH_MIN``); the object's place is where it
    rests at the terminal state (``final_places``)."""
    places = record_field(record, "final_places", "{}")
    places = json.loads(places) if isinstance(places, str) else dict(places)
    g_step, p_step = record_field(record, "first_grasp_step"), record_field(record, "first_pull_step")
    if g_step is not None and (p_step is None or g_step <= p_step):
        obj = str(record_field(record, "first_grasp_object"))
        return Choice(obj, places.get(obj))
    if p_step is not None:
        return Choice(f"drawer:{record_field(record, 'first_pull_fixture')}", None)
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
    scene_json = record_field(record, "scene_json")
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
