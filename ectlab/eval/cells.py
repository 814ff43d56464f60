"""Perturbation cells (LIBERO-PRO style) and the evaluation episodes they generate.

A *cell* maps a training-distribution episode ``(scene s, instruction l, goals)`` of a task
to a perturbed one. Each declares ``counterfactual``: whether it changes the action the
task requires (paper Table key_trajectory_decomposition, Delta_a):

======  ==============  =====================================================================
cell    counterfactual  what changes
======  ==============  =====================================================================
id      no              nothing: the training distribution and the original instruction
sem     no              the instruction, paraphrased with templates never used in training
                        (:mod:`.instructions`); same scene, same goals
obj     no              every object's look (colour, size scale in [0.85, 1.15], texture);
                        types unchanged; an object whose colour the instruction names
                        ("black bowl", "white mug") keeps its colour (texture/scale only)
swap    yes             the positions of a goal-relevant object or fixture and another one
                        are exchanged; instruction unchanged (see :func:`apply_swap`)
task    yes             a new instruction and goal in the same scene, a combination never
                        demonstrated (see :func:`apply_task`)
env     no              table colour, floor colour, light intensity
======  ==============  =====================================================================

Episodes. ``make_episodes(suite, task, cell, n, seed)`` gives ``n`` :class:`Episode`. Episode
``i`` of every cell starts from the same *base* scene (drawn from the task's layout
distribution with seed ``derive_seed(seed, "eval-scene", suite, task, i)``), so cells are
paired; the cell's own draws use ``derive_seed(seed, "eval-cell", suite, task, cell, i)``.
When a cell cannot be applied to a base scene (no valid swap), the base scene is redrawn
with a retry index (recorded in ``info["retry"]``). Everything is deterministic for a seed.

Delivered instruction (paper App. B, LIBERO-PRO issue #14). ``Episode.cell_instruction`` is
the cell's own text (the language the goal predicate scores); ``Episode.instruction`` is
what the policy receives. Under the default ``protocol="fixed"`` every cell delivers its
own text, so ``sem`` and ``task`` deliver the perturbed text and ``id``/``obj``/``swap``/
``env`` deliver the original wording. ``protocol="release"`` reproduces the released
LIBERO-PRO code: the original instruction is delivered in every cell while the predicate
scores the perturbed task.

Storage: :func:`save_episodes` / :func:`load_episodes` (HDF5, one group per episode with
its scene JSON, goals, instructions and the full initial simulator state after reset, the
role of LIBERO's init-state files); :func:`write_cell_file` writes one file per suite and
cell (``<dir>/<suite>/<cell>.hdf5``).
"""
from __future__ import annotations

import json
import os
import re
from dataclasses import dataclass, field, replace
from pathlib import Path

import h5py
import numpy as np

from .. import __version__
from ..io import EpisodeFileError, as_str, episode_names, open_episode_file  # noqa: F401 (re-exported)
from ..seeding import derive_seed
from ..sim import assets
from ..sim.env import ManipulationEnv
from ..sim.scene import Environment, PlacedFixture, PlacedObject, Scene
from ..tasks.spec import WORKSPACE_X, WORKSPACE_Y, TaskSpec, sample_scene
from ..tasks.suites import SUITES, all_tasks, get_task, load_suite, task_names
from . import instructions as lang

FORMAT_VERSION = 1
CELLS = ("id", "sem", "obj", "swap", "task", "env")
PROTOCOLS = ("fixed", "release")


@dataclass(frozen=True)
class Cell:
    name: str
    counterfactual: bool          # changes the required action (Delta_a = 1)
    delivers_perturbed_text: bool  # the cell's instruction differs from the original
    description: str


CELL_INFO: dict[str, Cell] = {
    "id": Cell("id", False, False, "training distribution, original instruction"),
    "sem": Cell("sem", False, True, "paraphrased instruction (unseen templates), same scene and goals"),
    "obj": Cell("obj", False, False, "object appearance changed (colour, scale, texture), types unchanged"),
    "swap": Cell("swap", True, False, "positions of a goal-relevant item and another exchanged, instruction unchanged"),
    "task": Cell("task", True, True, "new instruction and goal in the same scene, never demonstrated"),
    "env": Cell("env", False, False, "table colour, floor colour and light intensity changed"),
}
NUISANCE_CELLS = tuple(c for c in CELLS if not CELL_INFO[c].counterfactual)
COUNTERFACTUAL_CELLS = tuple(c for c in CELLS if CELL_INFO[c].counterfactual)

# validity / geometry
MIN_CLEARANCE = 0.01        # m between footprints (as in task sampling)
SWAP_MIN_CHANGE = 0.08      # m: a swap must move a goal-relevant item at least this far
SPATIAL_MARGIN = 0.04       # m: a relation must pick its referent by at least this score gap
CABINET_MIN_X = 0.10        # cabinets further back are not reachable for the drawer pull
SCALE_RANGE = (0.85, 1.15)
LIGHT_RANGE = (0.45, 1.1)
BASKET_PAIR_MAX = 0.075     # two objects share the basket only if their footprints sum below this
DRAWER_SIDE_MARGIN = 0.12   # m: an object picked after opening a drawer keeps this far beside its path
PUSH_MIN_REACH = 0.17       # m: a push must start at least this far (planar) from the robot base
PUSHABLE = ("cube", "block")
MAX_RETRIES = 8


class CellError(RuntimeError):
    """A cell cannot be applied to this base scene (the caller redraws the scene)."""


# ----------------------------------------------------------------------------- episode
@dataclass
class Episode:
    suite: str
    task: str
    cell: str
    episode: int
    counterfactual: bool
    instruction: str              # delivered to the policy
    cell_instruction: str         # the cell's own text (what the goals correspond to)
    source_instruction: str       # the source task's training instruction
    goals: tuple                  # predicates scored at the terminal state
    source_goals: tuple           # the source task's predicates
    scene_json: str
    init_state: np.ndarray        # env.get_state() right after reset()
    image_size: int = 64
    control_hz: float = 20.0
    physics_dt: float = 0.002
    seed: int = 0
    protocol: str = "fixed"
    info: dict = field(default_factory=dict)

    @property
    def scene(self) -> Scene:
        return Scene.from_json(self.scene_json)

    @property
    def key(self) -> str:
        return f"{self.suite}/{self.task}/{self.cell}/{self.episode}"

    def make_env(self, render: bool = True, image_size: int | None = None) -> ManipulationEnv:
        return ManipulationEnv(self.scene, image_size or self.image_size, self.control_hz, self.physics_dt,
                               render=render)

    def __eq__(self, other) -> bool:   # dataclass eq cannot compare arrays
        if not isinstance(other, Episode):
            return NotImplemented
        a, b = self.__dict__, other.__dict__
        return all((np.array_equal(a[k], b[k]) if k == "init_state" else a[k] == b[k]) for k in a)


def delivered_instruction(cell_text: str, source_text: str, protocol: str = "fixed") -> str:
    """What the policy receives (App. B): the cell's text (``fixed``), or always the source
    task's wording (``release``: LIBERO-PRO's released code reads it from the file name)."""
    if protocol not in PROTOCOLS:
        raise ValueError(f"unknown protocol {protocol!r}; known: {PROTOCOLS}")
    return cell_text if protocol == "fixed" else source_text


# ----------------------------------------------------------------------------- geometry
def object_radius(o: PlacedObject) -> float:
    return assets.OBJECT_TYPES[o.type].footprint * o.look.scale


def _box_hit(center, yaw, half, p, r) -> bool:
    """Whether a disc (p, r) overlaps a box (center, yaw, half extents)."""
    c, s = np.cos(yaw), np.sin(yaw)
    d = np.subtract(p, center)
    q = np.abs([c * d[0] + s * d[1], -s * d[0] + c * d[1]])
    return bool(q[0] < half[0] + r and q[1] < half[1] + r)


def drawer_sweep(f: PlacedFixture) -> tuple[tuple[float, float], tuple[float, float]]:
    """(centre, half extents) in the cabinet frame of the area the opened drawer and the
    pulling gripper sweep, in front of the cabinet."""
    hx, hy = assets.CABINET_HALF
    x0, x1 = -(hx + assets.HANDLE_OFFSET), -(hx + assets.HANDLE_OFFSET + assets.DRAWER_TRAVEL)
    return ((x0 + x1) / 2, 0.0), (abs(x1 - x0) / 2, hy)


def beside_drawer(f: PlacedFixture) -> tuple[float, tuple[float, float]]:
    """(centre x, half extents) in the cabinet frame of the area beside the opened drawer
    (its sides, from the carcass front to the drawer front, widened by DRAWER_SIDE_MARGIN)."""
    hx, hy = assets.CABINET_HALF
    x0, x1 = -hx + 0.05, -(hx + assets.DRAWER_TRAVEL + 0.01)
    return (x0 + x1) / 2, (abs(x0 - x1) / 2, hy + DRAWER_SIDE_MARGIN)


def invalid_reason(scene: Scene, goals=()) -> str | None:
    """Why ``scene`` is not a valid evaluation scene (None when valid): overlapping
    footprints (object scale included), objects outside the workspace, fixtures off the
    table, a cabinet too far back; for an ``open`` goal an object in the drawer's path, or an
    object to be picked afterwards within ``DRAWER_SIDE_MARGIN`` beside that path (the arm
    reaching for it knocks the drawer shut); for a push, a start point closer than
    ``PUSH_MIN_REACH`` to the robot base (the arm cannot push from there)."""
    objs, fixs = scene.objects, scene.fixtures
    for o in objs:
        if not (WORKSPACE_X[0] <= o.pos[0] <= WORKSPACE_X[1] and WORKSPACE_Y[0] <= o.pos[1] <= WORKSPACE_Y[1]):
            return f"{o.name} outside the workspace"
    for f in fixs:
        hx, hy = assets.FIXTURE_TYPES[f.type].footprint
        if abs(f.pos[1]) + hy > 0.48 or f.pos[0] + hx > 0.44 or f.pos[0] - hx < -0.34:
            return f"{f.name} off the table"
        if f.type == "cabinet" and f.pos[0] < CABINET_MIN_X:
            return f"{f.name} too far back to open"
    for i, a in enumerate(fixs):
        for b in fixs[i + 1:]:
            ha, hb = assets.FIXTURE_TYPES[a.type].footprint, assets.FIXTURE_TYPES[b.type].footprint
            d = np.abs(np.subtract(a.pos, b.pos))
            if d[0] < ha[0] + hb[0] + MIN_CLEARANCE and d[1] < ha[1] + hb[1] + MIN_CLEARANCE:
                return f"{a.name} overlaps {b.name}"
    for i, a in enumerate(objs):
        ra = object_radius(a)
        for b in objs[i + 1:]:
            if np.hypot(*np.subtract(a.pos, b.pos)) < ra + object_radius(b) + MIN_CLEARANCE:
                return f"{a.name} overlaps {b.name}"
        for f in fixs:
            if _box_hit(f.pos, f.yaw, assets.FIXTURE_TYPES[f.type].footprint, a.pos, ra):
                return f"{a.name} overlaps {f.name}"
    goals = [tuple(g) for g in goals]
    for k, g in enumerate(goals):
        if g[0] != "open":
            continue
        f = scene.fixture(g[1])
        (cx, cy), half = drawer_sweep(f)
        c, s = np.cos(f.yaw), np.sin(f.yaw)
        center = (f.pos[0] + c * cx - s * cy, f.pos[1] + s * cx + c * cy)
        later = {h[1] for h in goals[k + 1:] if h[0] != "open"}
        for a in objs:
            if _box_hit(center, f.yaw, half, a.pos, object_radius(a)):
                return f"{a.name} is in the path of {f.name}'s drawer"
            # the arm reaching for an object right beside the open drawer pushes it shut
            if a.name in later:
                bx, bhalf = beside_drawer(f)
                bcenter = (f.pos[0] + c * bx, f.pos[1] + s * bx)
                if _box_hit(bcenter, f.yaw, bhalf, a.pos, 0.0):
                    return f"{a.name} is beside {f.name}'s open drawer"
    from ..sim.robot import BASE_POS
    from ..tasks.spec import REGIONS
    for g in goals:
        if g[0] != "at":
            continue
        o = scene.object(g[1])
        p = np.asarray(o.pos, dtype=float)
        u = np.asarray(REGIONS[g[2]][0]) - p
        if np.linalg.norm(u) < 1e-6:
            continue
        start = p - u / np.linalg.norm(u) * (object_radius(o) + 0.035)
        if np.hypot(*(start - BASE_POS[:2])) < PUSH_MIN_REACH:
            return f"pushing {o.name} would start too close to the robot base"
    return None


def with_pos(scene: Scene, moves: dict[str, tuple[float, float]]) -> Scene:
    fx = tuple(replace(f, pos=tuple(float(v) for v in moves[f.name])) if f.name in moves else f
               for f in scene.fixtures)
    ob = tuple(replace(o, pos=tuple(float(v) for v in moves[o.name])) if o.name in moves else o
               for o in scene.objects)
    return Scene(fx, ob, scene.environment)


_with_pos = with_pos        # the old private name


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


# ----------------------------------------------------------------------------- cells
@dataclass
class Perturbed:
    scene: Scene
    text: str
    goals: tuple
    info: dict


def training_instructions() -> set[str]:
    return {t.instruction for t in all_tasks()}


def same_scene_family(a: TaskSpec, b: TaskSpec) -> bool:
    """Whether two tasks share one scene distribution (as all Goal tasks do)."""
    return a.fixtures == b.fixtures and a.objects == b.objects and a.noise == b.noise


def family_pairs(spec: TaskSpec) -> tuple[set[str], set[tuple]]:
    """Training instructions and goal lists demonstrated in ``spec``'s scene family."""
    fam = [t for t in load_suite(spec.suite) if same_scene_family(t, spec)]
    return {t.instruction for t in fam}, {tuple(t.goals) for t in fam}


def referent_goals(spec: TaskSpec, scene: Scene) -> tuple[tuple, float]:
    """Spatial: the source goal with its object re-resolved from the instruction's relation
    in ``scene`` (the two bowls are identical, so the instruction, not the name, decides)."""
    g = spec.goals[0]
    if spec.suite != "spatial":
        return tuple(spec.goals), float("inf")
    res = lang.resolve_np(lang.noun_phrases(spec)[g[1]], lang.layout(scene))
    return ((g[0], res.name, g[2]),), res.margin


def apply_id(spec, base, rng) -> Perturbed:
    return Perturbed(base, spec.instruction, tuple(spec.goals), {"rule": "id"})


def apply_sem(spec, base, rng) -> Perturbed:
    nps = lang.noun_phrases(spec)
    banned = training_instructions()
    for _ in range(50):
        text = lang.render_instruction(spec.goals, nps, base, lang.SUITE_STYLE[spec.suite], rng)
        if text not in banned:
            return Perturbed(base, text, tuple(spec.goals), {"rule": "paraphrase"})
    raise CellError(f"{spec.name}: no paraphrase outside the training instructions")


def named_colour_types(instruction: str) -> set[str]:
    """Object types whose colour the instruction names ("black bowl" -> {"bowl"})."""
    out = set()
    for c in lang.COLOR_WORDS:
        for t in lang.OBJECT_NOUNS:
            if re.search(rf"\b{c} {t}\b", instruction):
                out.add(t)
    return out


def apply_obj(spec, base, rng) -> Perturbed:
    keep = named_colour_types(spec.instruction)
    colours = sorted(assets.COLORS)
    for attempt in range(30):
        shrink = 1.0 if attempt < 15 else 0.5      # later attempts draw smaller scale changes
        objs, looks = [], {}
        for o in base.objects:
            old = o.look
            lo, hi = SCALE_RANGE
            scale = float(rng.uniform(1.0 + (lo - 1.0) * shrink, 1.0 + (hi - 1.0) * shrink))
            if o.type in keep:
                color = old.color
                texture = str(rng.choice([t for t in assets.TEXTURES if t != "none"]))
            else:
                color = str(rng.choice([c for c in colours if c != old.color]))
                texture = str(rng.choice(assets.TEXTURES))
            app = assets.Appearance(color=color, scale=round(scale, 4), texture=texture)
            objs.append(replace(o, appearance=app))
            looks[o.name] = [app.color, app.scale, app.texture]
        scene = Scene(base.fixtures, tuple(objs), base.environment)
        if invalid_reason(scene, spec.goals) is None:
            return Perturbed(scene, spec.instruction, tuple(spec.goals),
                             {"rule": "appearance", "appearance": looks, "kept_colour": sorted(keep)})
    raise CellError(f"{spec.name}: no valid appearance change")


def apply_env(spec, base, rng) -> Perturbed:
    d = Environment()
    def colour(ref):
        for _ in range(100):
            c = rng.uniform(0.1, 0.9, 3)
            if np.linalg.norm(c - np.asarray(ref)) >= 0.3:
                return tuple(round(float(v), 4) for v in c)
        return tuple(float(v) for v in (1 - np.asarray(ref)))
    light = float(rng.uniform(*LIGHT_RANGE))
    if abs(light - d.light_intensity) < 0.12:
        light = d.light_intensity + (0.2 if light < d.light_intensity else -0.2)
    env = Environment(table_color=colour(d.table_color), floor_color=colour(d.floor_color),
                      light_intensity=round(light, 4))
    scene = Scene(base.fixtures, base.objects, env)
    return Perturbed(scene, spec.instruction, tuple(spec.goals),
                     {"rule": "environment", "table_color": list(env.table_color),
                      "floor_color": list(env.floor_color), "light_intensity": env.light_intensity})


# ---- swap
def _requirement(goals, scene: Scene) -> list[np.ndarray]:
    """One signature per stage, the positions that fix its action: (object, destination)
    for a placement, (object, region centre) for a push, (cabinet,) for opening."""
    from ..tasks.spec import REGIONS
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

    def add(tier, a, b):
        key = frozenset((a, b))
        if a == b or key in seen or _look(base, a) == _look(base, b):
            return
        seen.add(key)
        out.append((tier, a, b))
    for a in goal_objs:
        for b in objs:
            add(0, a, b)
    for a in goal_fix:
        for b in fixs:
            add(1, a, b)
    for a in goal_objs:
        for b in fixs:
            add(2, a, b)
    for a in goal_fix:
        for b in objs:
            add(2, a, b)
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


# ---- task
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


APPLY = {"id": apply_id, "sem": apply_sem, "obj": apply_obj, "swap": apply_swap, "task": apply_task,
         "env": apply_env}


def perturb(spec: TaskSpec, cell: str, base: Scene, rng: np.random.Generator) -> Perturbed:
    if cell not in APPLY:
        raise ValueError(f"unknown cell {cell!r}; known: {CELLS}")
    return APPLY[cell](spec, base, rng)


# ----------------------------------------------------------------------------- episodes
def base_scene(spec: TaskSpec, seed: int, index: int, retry: int = 0) -> Scene:
    parts = (seed, "eval-scene", spec.suite, spec.name, index) + ((retry,) if retry else ())
    return sample_scene(spec, np.random.default_rng(derive_seed(*parts)))


def make_episodes(suite: str, task: str, cell: str, n: int, seed: int, image_size: int = 64,
                  control_hz: float = 20.0, physics_dt: float = 0.002, protocol: str = "fixed",
                  start: int = 0, env_cache: dict | None = None) -> list[Episode]:
    """Episodes ``start .. start + n - 1`` of ``cell`` for one task (see the module docstring)."""
    if cell not in CELL_INFO:
        raise ValueError(f"unknown cell {cell!r}; known: {CELLS}")
    delivered_instruction("", "", protocol)             # validates the protocol
    spec = get_task(suite, task)
    cache = env_cache if env_cache is not None else {}
    out = []
    for i in range(start, start + n):
        for retry in range(MAX_RETRIES):
            base = base_scene(spec, seed, i, retry)
            parts = (seed, "eval-cell", suite, task, cell, i) + ((retry,) if retry else ())
            try:
                p = perturb(spec, cell, base, np.random.default_rng(derive_seed(*parts)))
                break
            except CellError:
                continue
        else:
            raise CellError(f"{suite}/{task}: cell {cell!r} failed on {MAX_RETRIES} base scenes (episode {i})")
        info = dict(p.info, retry=retry)
        state = initial_state(p.scene, image_size, control_hz, physics_dt, cache)
        out.append(Episode(
            suite=suite, task=task, cell=cell, episode=i, counterfactual=CELL_INFO[cell].counterfactual,
            instruction=delivered_instruction(p.text, spec.instruction, protocol), cell_instruction=p.text,
            source_instruction=spec.instruction, goals=tuple(tuple(g) for g in p.goals),
            source_goals=tuple(tuple(g) for g in spec.goals), scene_json=p.scene.to_json(), init_state=state,
            image_size=int(image_size), control_hz=float(control_hz), physics_dt=float(physics_dt),
            seed=int(seed), protocol=protocol, info=info))
    return out


def initial_state(scene: Scene, image_size: int, control_hz: float, physics_dt: float,
                  cache: dict | None = None) -> np.ndarray:
    """``env.get_state()`` right after ``reset()`` (no rendering needed; physics is identical)."""
    cache = cache if cache is not None else {}
    env = cache.get("env")
    key = (image_size, control_hz, physics_dt)
    if env is not None and cache.get("key") == key and env.same_structure(scene):
        env.set_scene(scene)
    else:
        if env is not None:
            env.close()
        env = ManipulationEnv(scene, image_size, control_hz, physics_dt, render=False)
        cache["env"], cache["key"] = env, key
    env.reset()
    return env.get_state()


def make_suite_cell(suite: str, cell: str, n: int, seed: int, tasks: list[str] | None = None,
                    **kw) -> list[Episode]:
    cache: dict = {}
    out = []
    for t in tasks or task_names(suite):
        out += make_episodes(suite, t, cell, n, seed, env_cache=cache, **kw)
    return out


# ----------------------------------------------------------------------------- storage
_SCALARS = ("suite", "task", "cell", "episode", "counterfactual", "instruction", "cell_instruction",
            "source_instruction", "image_size", "control_hz", "physics_dt", "seed", "protocol")
_JSON = ("goals", "source_goals", "info")


def save_episodes(path: str | os.PathLike, episodes: list[Episode]) -> Path:
    """Write episodes to an HDF5 file (atomically: a temporary name, then renamed)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".partial")
    with h5py.File(tmp, "w") as f:
        f.attrs.update({"format_version": FORMAT_VERSION, "kind": "ectlab_eval_episodes",
                        "ectlab_version": __version__, "n_episodes": len(episodes),
                        "suites": json.dumps(sorted({e.suite for e in episodes})),
                        "cells": json.dumps(sorted({e.cell for e in episodes}))})
        grp = f.create_group("episodes")
        for k, e in enumerate(episodes):
            g = grp.create_group(f"ep_{k:06d}")
            for a in _SCALARS:
                v = getattr(e, a)
                g.attrs[a] = bool(v) if isinstance(v, (bool, np.bool_)) else v
            for a in _JSON:
                g.attrs[a] = json.dumps(getattr(e, a), sort_keys=True)
            g.attrs["scene"] = e.scene_json
            g.create_dataset("init_state", data=np.asarray(e.init_state, dtype=np.float64))
    os.replace(tmp, path)
    return path


def _goal_tuple(x) -> tuple:
    return tuple(tuple(g) for g in x)


def load_episodes(path: str | os.PathLike) -> list[Episode]:
    """Read :func:`save_episodes`' file; a missing or malformed file raises EpisodeFileError."""
    with open_episode_file(path) as f:
        out = []
        for name in episode_names(f):
            g = f["episodes"][name]
            a = {k: g.attrs[k] for k in _SCALARS}
            s = as_str
            out.append(Episode(
                suite=s(a["suite"]), task=s(a["task"]), cell=s(a["cell"]), episode=int(a["episode"]),
                counterfactual=bool(a["counterfactual"]), instruction=s(a["instruction"]),
                cell_instruction=s(a["cell_instruction"]), source_instruction=s(a["source_instruction"]),
                goals=_goal_tuple(json.loads(g.attrs["goals"])),
                source_goals=_goal_tuple(json.loads(g.attrs["source_goals"])),
                scene_json=s(g.attrs["scene"]), init_state=g["init_state"][()],
                image_size=int(a["image_size"]), control_hz=float(a["control_hz"]),
                physics_dt=float(a["physics_dt"]), seed=int(a["seed"]), protocol=s(a["protocol"]),
                info=json.loads(g.attrs["info"])))
    return out


def episode_file(out_dir: str | os.PathLike, suite: str, cell: str) -> Path:
    return Path(out_dir) / suite / f"{cell}.hdf5"


def write_cell_file(out_dir: str | os.PathLike, suite: str, cell: str, n: int, seed: int,
                    tasks: list[str] | None = None, **kw) -> Path:
    """All tasks' episodes of one suite and cell -> ``<out_dir>/<suite>/<cell>.hdf5``."""
    eps = make_suite_cell(suite, cell, n, seed, tasks=tasks, **kw)
    return save_episodes(episode_file(out_dir, suite, cell), eps)


__all__ = ["with_pos", "CELLS", "CELL_INFO", "Cell", "Episode", "CellError", "EpisodeFileError", "SUITES",
           "make_episodes", "make_suite_cell", "save_episodes", "load_episodes", "write_cell_file",
           "episode_file", "delivered_instruction", "perturb", "task_options", "swap_candidates",
           "invalid_reason", "named_colour_types", "NUISANCE_CELLS", "COUNTERFACTUAL_CELLS", "PROTOCOLS"]


def main(argv=None) -> None:
    """``python -m ectlab.eval.cells --out-dir DIR --suite S --cell C --n N --seed K``: write
    ``DIR/S/C.hdf5`` with N episodes of every task (or ``--tasks``)."""
    import argparse
    ap = argparse.ArgumentParser(description="write one suite x cell episode file")
    ap.add_argument("--out-dir", required=True)
    ap.add_argument("--suite", required=True, choices=SUITES)
    ap.add_argument("--cell", required=True, choices=CELLS)
    ap.add_argument("--n", type=int, required=True)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--tasks", nargs="*", default=None)
    ap.add_argument("--image-size", type=int, default=64)
    ap.add_argument("--control-hz", type=float, default=20.0)
    ap.add_argument("--physics-dt", type=float, default=0.002)
    ap.add_argument("--protocol", choices=PROTOCOLS, default="fixed")
    a = ap.parse_args(argv)
    p = write_cell_file(a.out_dir, a.suite, a.cell, a.n, a.seed, tasks=a.tasks, image_size=a.image_size,
                        control_hz=a.control_hz, physics_dt=a.physics_dt, protocol=a.protocol)
    print(p)


if __name__ == "__main__":
    main()
