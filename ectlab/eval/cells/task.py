"""The ``task`` cell (counterfactual): a new instruction and goal in the same scene, a
combination never demonstrated (:func:`task_options`, :func:`apply_task`)."""
from __future__ import annotations

from ...sim import assets
from ...sim.scene import Scene
from ...tasks.spec import TaskSpec
from .. import instruction_grammar as lang
from .demonstrated import family_pairs
from .registry import CellError, Perturbed

BASKET_PAIR_MAX = 0.075     # two objects share the basket only if their footprints sum below this
PUSHABLE = ("cube", "block")


def _task_options_spatial(spec, base):
    g = spec.goals[0]
    out = [("R_s3", (("in", g[1], "basket"),))] if any(f.type == "basket" for f in base.fixtures) else []
    out += [("R_s3", (("on", g[1], f.name),)) for f in base.fixtures if f.type == "cabinet"]
    return out


def _task_options_object(spec, base):
    g = spec.goals[0]
    return [("R_o_object", (("in", o.name, g[2]),)) for o in base.objects if o.name != g[1]]


def _dest_goals(obj: str, scene: Scene):
    out = []
    for f in scene.fixtures:
        if f.type == "plate":
            out.append(("on", obj, f.name))
        elif f.type == "basket":
            out.append(("in", obj, f.name))
        elif f.type == "cabinet":
            out.append(("on", obj, f.name))
    return out


def goal_options(spec, base) -> list[tuple[str, tuple]]:
    """Goal: every goal of the scene not among the ten demonstrated ones (objects x
    destinations, and pushes of pushable objects), with the field it changes relative to the
    source: ``R_g1`` verb, ``R_g2`` object, ``R_g3`` destination, ``R_g4`` several."""
    _, trained = family_pairs(spec)
    trained_goals = {g for gs in trained for g in gs}
    universe = []
    for o in base.objects:
        universe += _dest_goals(o.name, base)
        if o.type in PUSHABLE:
            universe.append(("at", o.name, "table_center"))
    novel = [g for g in universe if g not in trained_goals]
    src = spec.goals[0]
    out = []
    for g in novel:
        same_obj = src[0] != "open" and g[1] == src[1]
        same_dest = src[0] in ("on", "in") and g[0] == src[0] and g[2] == src[2]
        same_verb = (src[0] == "at") == (g[0] == "at") and src[0] != "open"
        if same_obj and same_verb:
            rule = "R_g3"            # new destination
        elif same_dest:
            rule = "R_g2"            # new object
        elif not same_verb and (same_obj or src[0] == "open"):
            rule = "R_g1"            # new verb
        else:
            rule = "R_g4"            # several fields
        out.append((rule, (g,)))
    return out


def _task_options_goal(spec, base):
    out = goal_options(spec, base)
    close = [o for o in out if o[0] in ("R_g1", "R_g2", "R_g3")]
    return close or out


def _long_ok(goals, scene: Scene) -> bool:
    gs = list(goals)
    objs = [g[1] for g in gs if g[0] != "open"]
    if len(set(objs)) != len(objs):
        return False
    for i, g in enumerate(gs):
        if g[0] == "in" and scene.fixture(g[2]).type == "cabinet":
            if not any(h[0] == "open" and h[1] == g[2] for h in gs[:i]):
                return False
        if g[0] == "at" and scene.object(g[1]).type not in PUSHABLE:
            return False
    dests = [g[2] for g in gs if g[0] in ("on", "in")]
    for d in set(dests):
        inside = [g[1] for g in gs if g[0] in ("on", "in") and g[2] == d]
        if len(inside) < 2:
            continue
        if scene.fixture(d).type != "basket":
            return False
        if sum(assets.OBJECT_TYPES[scene.object(o).type].footprint for o in inside) > BASKET_PAIR_MAX:
            return False
    return True


def _task_options_long(spec, base):
    goals = [tuple(g) for g in spec.goals]
    used = {g[1] for g in goals if g[0] != "open"}
    distractors = [o.name for o in base.objects if o.name not in used]
    out = []
    for k, g in enumerate(goals):
        if g[0] == "open":
            continue
        for d in distractors:                                   # R10,1: another object
            new = list(goals)
            new[k] = (g[0], d, g[2])
            out.append(("R_10_1", tuple(new)))
        if g[0] in ("on", "in"):                                # R10,2: another destination
            for nd in _dest_goals(g[1], base):
                if nd != g:
                    new = list(goals)
                    new[k] = nd
                    out.append(("R_10_2", tuple(new)))
    return [(r, gs) for r, gs in out if gs != tuple(goals) and _long_ok(gs, base)]


_TASK_OPTIONS = {"spatial": _task_options_spatial, "object": _task_options_object,
                 "goal": _task_options_goal, "long": _task_options_long}


def task_options(spec: TaskSpec, base: Scene) -> list[tuple[str, tuple]]:
    """Counterfactual tasks of a source task in its scene, as (rule, goals):

    * Spatial ``R_s3``: the referred bowl into the basket (or on top of a cabinet) instead of
      on the plate.
    * Object ``R_o_object``: a distractor object into the basket.
    * Goal: goals not among the ten demonstrated ones (objects x {plate, basket, cabinet top}
      and pushes of pushable objects), preferring those that change one field of the source:
      ``R_g1`` verb, ``R_g2`` object, ``R_g3`` destination (``R_g4``: several).
    * Long ``R_10_1``: one stage's object replaced by a distractor; ``R_10_2``: one stage's
      destination replaced by another fixture (two objects share a basket only if they fit,
      never a plate or cabinet top; the drawer only after opening it).
    Options equal to a demonstrated (scene family, instruction) or goal pair are dropped.
    """
    opts = _TASK_OPTIONS[spec.suite](spec, base)
    texts, goal_sets = family_pairs(spec)
    out = []
    for rule, goals in opts:
        text = task_text(spec, goals, base)
        if text in texts or tuple(goals) in goal_sets:
            continue
        out.append((rule, tuple(goals)))
    return out


def task_text(spec: TaskSpec, goals, scene: Scene) -> str:
    """Training-style wording of a counterfactual task of ``spec`` (same noun phrases)."""
    return lang.render_instruction(goals, lang.noun_phrases(spec), scene, lang.SUITE_STYLE[spec.suite])


def apply_task(spec, base, rng) -> Perturbed:
    """A new instruction and goal in the same scene (:func:`task_options`, one drawn per episode)."""
    opts = task_options(spec, base)
    if not opts:
        raise CellError(f"{spec.name}: no counterfactual task")
    rule, goals = opts[int(rng.integers(len(opts)))]
    text = task_text(spec, goals, base)
    return Perturbed(base, text, goals, {"rule": rule})
