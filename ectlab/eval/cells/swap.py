"""The ``swap`` cell (counterfactual): the positions of a goal-relevant item and another
item exchanged, instruction unchanged (:func:`apply_swap`), its candidates
(:func:`swap_candidates`) and how far an exchange moves the required action
(:func:`requirement_change`)."""
from __future__ import annotations

import numpy as np

from ...sim.scene import Scene
from ...tasks.spec import TaskSpec
from ...tasks.validity import invalid_reason, with_pos
from .. import instruction_grammar as lang
from .registry import CellError, Perturbed

SWAP_MIN_CHANGE = 0.08      # m: a swap must move a goal-relevant item at least this far
SPATIAL_MARGIN = 0.04       # m: a relation must pick its referent by at least this score gap


def _pos(scene: Scene, name: str) -> tuple[float, float]:
    for x in (*scene.fixtures, *scene.objects):
        if x.name == name:
            return tuple(x.pos)
    raise KeyError(name)


def _look(scene: Scene, name: str):
    for o in scene.objects:
        if o.name == name:
            return ("object", o.type, o.look)
    f = scene.fixture(name)
    return ("fixture", f.type, f.color)


def referent_goals(spec: TaskSpec, scene: Scene) -> tuple[tuple, float]:
    """Spatial: the source goal with its object re-resolved from the instruction's relation
    in ``scene`` (the two bowls are identical, so the instruction, not the name, decides)."""
    g = spec.goals[0]
    if spec.suite != "spatial":
        return tuple(spec.goals), float("inf")
    res = lang.resolve_np(lang.noun_phrases(spec)[g[1]], lang.layout(scene))
    return ((g[0], res.name, g[2]),), res.margin


def _requirement(goals, scene: Scene) -> list[np.ndarray]:
    """One signature per stage, the positions that fix its action: (object, destination)
    for a placement, (object, region centre) for a push, (cabinet,) for opening."""
    from ...tasks.spec import REGIONS
    out = []
    for g in goals:
        if g[0] == "open":
            p = _pos(scene, g[1])
            out.append(np.array([*p, *p]))
        elif g[0] == "at":
            out.append(np.array([*_pos(scene, g[1]), *REGIONS[g[2]][0]]))
        else:
            out.append(np.array([*_pos(scene, g[1]), *_pos(scene, g[2])]))
    return out


def requirement_change(goals_a, scene_a: Scene, goals_b, scene_b: Scene) -> float:
    """How far (m) the required action moves: the smallest, over matchings of the stages
    (order-free: two objects bound for one basket may be exchanged), of the largest
    displacement of a matched stage's object or destination."""
    from itertools import permutations
    a, b = _requirement(goals_a, scene_a), _requirement(goals_b, scene_b)
    if len(a) != len(b):
        return float("inf")
    best = float("inf")
    for perm in permutations(range(len(b))):
        worst = 0.0
        for i, j in enumerate(perm):
            if (goals_a[i][0] == "open") != (goals_b[j][0] == "open"):
                worst = float("inf")
                break
            d = a[i] - b[j]
            worst = max(worst, float(np.hypot(d[0], d[1])), float(np.hypot(d[2], d[3])))
        best = min(best, worst)
    return best


def _swap_goals(spec, scene) -> tuple[tuple, str | None]:
    goals, margin = referent_goals(spec, scene)
    if margin < SPATIAL_MARGIN:
        return goals, f"relation ambiguous (margin {margin:.3f} m)"
    return goals, None


def _relocate(scene: Scene, fixed: set[str], goals, rng, tries: int = 300) -> tuple[Scene, list[str]] | None:
    """Move objects that collide (other than ``fixed``) to free, reachable spots."""
    moved: list[str] = []
    for _ in range(len(scene.objects)):
        reason = invalid_reason(scene, goals)
        if reason is None:
            return scene, moved
        name = next((o.name for o in scene.objects if o.name not in fixed and reason.startswith(o.name)), None)
        if name is None:
            name = next((o.name for o in scene.objects if o.name not in fixed and o.name in reason), None)
        if name is None:
            return None
        for _ in range(tries):
            p = (float(rng.uniform(-0.25, 0.22)), float(rng.uniform(-0.28, 0.28)))
            cand = with_pos(scene, {name: p})
            r = invalid_reason(cand, goals)
            if r is None or name not in r:
                scene = cand
                moved.append(name)
                break
        else:
            return None
    return (scene, moved) if invalid_reason(scene, goals) is None else None


def swap_candidates(spec: TaskSpec, base: Scene) -> list[tuple[int, str, str]]:
    """(tier, a, b) exchanges to try. Tier 0: a goal object with another object; tier 1: a
    goal fixture (destination / cabinet) with another fixture; tier 2: a goal-relevant item
    with an item of the other kind. Identical-looking pairs (the Spatial bowls) are excluded:
    exchanging them changes nothing visible."""
    goal_objs, goal_fix = [], []
    for g in spec.goals:
        if g[0] == "open":
            goal_fix.append(g[1])
        else:
            goal_objs.append(g[1])
            if g[0] in ("on", "in"):
                goal_fix.append(g[2])
    if spec.suite == "spatial":          # either bowl can become the referent
        goal_objs = [o.name for o in base.objects if o.type == "bowl"]
    objs = [o.name for o in base.objects]
    fixs = [f.name for f in base.fixtures]
    out, seen = [], set()
    for tier, firsts, seconds in ((0, goal_objs, objs), (1, goal_fix, fixs), (2, goal_objs, fixs),
                                  (2, goal_fix, objs)):
        for a in firsts:
            for b in seconds:
                key = frozenset((a, b))
                if a == b or key in seen or _look(base, a) == _look(base, b):
                    continue
                seen.add(key)
                out.append((tier, a, b))
    return out


def apply_swap(spec, base, rng) -> Perturbed:
    """Exchange the planar positions of a goal-relevant item and another item (each keeps its
    heading); instruction unchanged. Candidates come in tiers (:func:`swap_candidates`); the
    first tier with a valid candidate is used and one of its valid candidates drawn. Valid:
    :func:`invalid_reason` is None, the required action changes (:func:`requirement_change`
    >= ``SWAP_MIN_CHANGE``: exchanging two objects bound for one basket does not count), and in Spatial the instruction's relation still picks one
    bowl by >= ``SPATIAL_MARGIN`` (the goal then names that bowl). If no exchange is valid
    (the Goal cabinet, whose footprint fits nowhere else), the objects an exchange of fixtures
    collides with are moved to free reachable spots (``info["relocated"]``)."""
    cands = swap_candidates(spec, base)

    def evaluate(scene):
        goals, why = _swap_goals(spec, scene)
        if why:
            return None, why
        why = invalid_reason(scene, goals)
        if why:
            return None, why
        change = requirement_change(tuple(spec.goals), base, goals, scene)
        if change < SWAP_MIN_CHANGE:
            return None, f"required action changes by only {change:.3f} m"
        return goals, None

    for tier in (0, 1, 2):
        valid = []
        for t, a, b in cands:
            if t != tier:
                continue
            scene = with_pos(base, {a: _pos(base, b), b: _pos(base, a)})
            goals, why = evaluate(scene)
            if goals is not None:
                valid.append((a, b, scene, goals))
        if valid:
            a, b, scene, goals = valid[int(rng.integers(len(valid)))]
            return Perturbed(scene, spec.instruction, goals,
                             {"rule": f"swap_tier{tier}", "swapped": [a, b], "relocated": []})
    # fallback: fixture exchanges with the colliding objects moved out of the way
    order = [c for c in cands if c[0] == 1] + [c for c in cands if c[0] == 0]
    for t, a, b in order:
        scene = with_pos(base, {a: _pos(base, b), b: _pos(base, a)})
        fixed = {a, b}
        goals, why = _swap_goals(spec, scene)
        if why:
            continue
        fixed |= {g[1] for g in goals if g[0] != "open"}
        rel = _relocate(scene, fixed, goals, rng)
        if rel is None:
            continue
        scene, moved = rel
        goals, why = evaluate(scene)
        if goals is not None:
            return Perturbed(scene, spec.instruction, goals,
                             {"rule": f"swap_tier{t}_relocated", "swapped": [a, b], "relocated": moved})
    raise CellError(f"{spec.name}: no valid swap for this layout")
