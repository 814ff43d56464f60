"""Evaluation cells of the layout study (paper App. H.1) and their stored episodes.

Every cell changes one factor relative to the original setting (Unseen obj. + pos. two):

==================  ==============  ===========================================================
cell                counterfactual  episodes (``n`` = the cell's configured count)
==================  ==============  ===========================================================
``id``              no              original layout (training noise), ``n`` per object
``sem``             no              the same scenes as ``id``, the paraphrase "pick the <object>
                                    and place it into the basket", ``n`` per object
``attribute``       no              original layout with an appearance changed, the instruction
                                    unchanged: variant ``white_jar`` (the jar -- the coffee can
                                    -- is white; target: the jar) and variant ``white_basket``
                                    (a white basket; targets cycle over the four objects by
                                    episode index), ``n`` per variant
``unseen_pos``      yes             the four objects and the basket at positions in no training
                                    layout (:func:`sample_unseen_scene`), ``n`` per object
``unseen_obj_pos``  yes             such a scene with the white jar, which no training demo
                                    shows (target: the jar), ``n`` episodes
``swap``            yes             the original layout with the can and the jar exchanged,
                                    instruction unchanged, either can the target, ``n`` per
                                    target; ``info["coinciding_layouts"]`` names the training
                                    layouts that demonstrate the swapped configuration
                                    (:func:`~ectlab.layout_study.family.coinciding_layouts`)
==================  ==============  ===========================================================

"In no training layout" is a distance check against every training layout: each entity
(object or basket) of an unseen-position scene lies more than ``min_distance`` m
(default :data:`UNSEEN_MIN_DISTANCE`) from its own nominal position in each of the four
layouts (:func:`training_distances`).  Training scenes stay within the placement noise
(+-0.02 m per axis for objects, +-0.01 m for the basket, at most 0.029 m) of those
positions, so the default 0.08 m keeps every unseen placement at least 0.05 m from any
training placement of that entity.  Every scene passes the evaluation validity check
:func:`ectlab.eval.cells.invalid_reason`.

Episode ``i`` of a cell and task draws from ``derive_seed(seed, "layout-eval", cell, task,
i)`` (a redraw after an invalid scene appends a retry index); ``id`` and ``sem`` share
their scenes (``"layout-eval"``, ``"id"``), so the two cells are paired.  Episodes are
:class:`ectlab.eval.cells.Episode` objects with ``suite = "layout"`` and are stored with
:func:`ectlab.eval.cells.save_episodes` (one file per cell), so the oracle and the
rollouts read them unchanged.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..eval.cells import Episode, initial_state, invalid_reason
from ..seeding import derive_seed
from ..sim import assets
from ..sim.scene import Scene
from ..tasks.spec import sample_scene
from .family import (ATTRIBUTE_COLOUR, BASE_LAYOUT, BASKET, LAYOUT_CELLS, LAYOUT_NAMES, OBJECTS, SUITE,
                     SWAP_PAIR, UNSEEN_OBJECT, coinciding_layouts, goals, instruction, layout_spec,
                     nominal_positions, paraphrase, swap_scene, task_name)

COUNTERFACTUAL = {"id": False, "sem": False, "attribute": False, "unseen_pos": True, "unseen_obj_pos": True,
                  "swap": True}
CELL_LABELS = {"id": "ID", "sem": "Paraphrase", "attribute": "Attribute", "unseen_pos": "Unseen pos.",
               "unseen_obj_pos": "Unseen obj. + pos.", "swap": "Swap"}
ATTRIBUTE_VARIANTS = ("white_jar", "white_basket")
UNSEEN_MIN_DISTANCE = 0.08       # m
#: Where unseen placements are drawn (reachable region of the table), m.
UNSEEN_OBJECT_BOX = ((-0.20, 0.20), (-0.28, 0.28))
UNSEEN_BASKET_BOX = ((-0.15, 0.16), (-0.20, 0.20))
MAX_TRIES = 400
MAX_RETRIES = 8


class LayoutCellError(RuntimeError):
    """A layout-study cell could not produce a valid scene (the message names cell and episode)."""


def training_distances(scene: Scene, layouts=LAYOUT_NAMES) -> dict[str, float]:
    """Entity -> smallest planar distance (m) from its position in ``scene`` to its nominal
    position in any of ``layouts``."""
    noms = [nominal_positions(n) for n in layouts]
    out = {}
    for x in (*scene.fixtures, *scene.objects):
        out[x.name] = float(min(np.hypot(x.pos[0] - nom[x.name][0], x.pos[1] - nom[x.name][1]) for nom in noms))
    return out


def in_no_training_layout(scene: Scene, min_distance: float = UNSEEN_MIN_DISTANCE, layouts=LAYOUT_NAMES) -> bool:
    """Whether every entity of ``scene`` lies more than ``min_distance`` from its own nominal
    position in every training layout."""
    return min(training_distances(scene, layouts).values()) > min_distance


def _with_colour(scene: Scene, obj: str | None = None, basket: bool = False) -> Scene:
    objects = tuple(replace(o, appearance=assets.Appearance(color=ATTRIBUTE_COLOUR)) if o.name == obj else o
                    for o in scene.objects)
    fixtures = tuple(replace(f, color=ATTRIBUTE_COLOUR) if (basket and f.name == BASKET) else f
                     for f in scene.fixtures)
    return Scene(fixtures, objects, scene.environment)


def sample_unseen_scene(rng: np.random.Generator, min_distance: float = UNSEEN_MIN_DISTANCE,
                        white_jar: bool = False) -> Scene:
    """The four objects and the basket at uniformly drawn positions (basket first, then the
    objects in order, each redrawn until it is more than ``min_distance`` from its own
    positions in every training layout and clear of what is placed), headings drawn as in
    training; the whole scene must pass :func:`invalid_reason`."""
    base = sample_scene(layout_spec(OBJECTS[0], BASE_LAYOUT), rng)
    noms = [nominal_positions(n) for n in LAYOUT_NAMES]

    def far(name, p):
        return all(np.hypot(p[0] - nom[name][0], p[1] - nom[name][1]) > min_distance for nom in noms)

    for _ in range(MAX_TRIES):
        (bx0, bx1), (by0, by1) = UNSEEN_BASKET_BOX
        bp = (float(rng.uniform(bx0, bx1)), float(rng.uniform(by0, by1)))
        if not far(BASKET, bp):
            continue
        fixtures = tuple(replace(f, pos=bp) for f in base.fixtures)
        placed: list = []
        for o in base.objects:
            for _ in range(MAX_TRIES):
                (x0, x1), (y0, y1) = UNSEEN_OBJECT_BOX
                p = (float(rng.uniform(x0, x1)), float(rng.uniform(y0, y1)))
                if not far(o.name, p):
                    continue
                cand = Scene(fixtures, tuple(placed) + (replace(o, pos=p),), base.environment)
                if invalid_reason(cand) is None:
                    placed.append(replace(o, pos=p))
                    break
            else:
                break
        if len(placed) != len(base.objects):
            continue
        scene = Scene(fixtures, tuple(placed), base.environment)
        if white_jar:
            scene = _with_colour(scene, obj=UNSEEN_OBJECT)
        if invalid_reason(scene, goals(OBJECTS[0])) is None and in_no_training_layout(scene, min_distance):
            return scene
    raise LayoutCellError(f"no unseen-position scene in {MAX_TRIES} tries (min_distance {min_distance} m)")


def _plan(cell: str, counts: dict[str, int]) -> list[tuple[str, int, dict]]:
    """(target object, episode index within (cell, task), info) of every episode of ``cell``."""
    n = int(counts[cell])
    if n < 0:
        raise ValueError(f"cell {cell!r}: episode count must be >= 0, got {n}")
    if cell in ("id", "sem", "unseen_pos"):
        return [(o, i, {}) for o in OBJECTS for i in range(n)]
    if cell == "unseen_obj_pos":
        return [(UNSEEN_OBJECT, i, {}) for i in range(n)]
    if cell == "swap":
        return [(o, i, {}) for o in SWAP_PAIR for i in range(n)]
    if cell == "attribute":
        out, per_task = [], {o: 0 for o in OBJECTS}
        for variant in ATTRIBUTE_VARIANTS:
            for i in range(n):
                o = UNSEEN_OBJECT if variant == "white_jar" else OBJECTS[i % len(OBJECTS)]
                out.append((o, per_task[o], {"variant": variant}))
                per_task[o] += 1
        return out
    raise ValueError(f"unknown layout-study cell {cell!r}; known: {list(LAYOUT_CELLS)}")


def _scene(cell: str, obj: str, i: int, info: dict, seed: int, min_distance: float) -> tuple[Scene, str, dict]:
    task = task_name(obj)
    spec = layout_spec(obj, BASE_LAYOUT)
    for retry in range(MAX_RETRIES):
        tail = (retry,) if retry else ()
        key = "id" if cell in ("id", "sem") else cell
        rng = np.random.default_rng(derive_seed(seed, "layout-eval", key, task, i, *tail))
        text = paraphrase(obj) if cell == "sem" else instruction(obj)
        extra = {"rule": cell, "retry": retry}
        if cell in ("id", "sem"):
            scene = sample_scene(spec, rng)
            extra["layout"] = BASE_LAYOUT
        elif cell == "attribute":
            scene = sample_scene(spec, rng)
            v = info["variant"]
            scene = _with_colour(scene, obj=UNSEEN_OBJECT) if v == "white_jar" else _with_colour(scene, basket=True)
            extra.update(layout=BASE_LAYOUT, variant=v, rule=f"attribute_{v}")
        elif cell in ("unseen_pos", "unseen_obj_pos"):
            scene = sample_unseen_scene(rng, min_distance, white_jar=cell == "unseen_obj_pos")
            d = training_distances(scene)
            extra.update(min_training_distance=round(min(d.values()), 4),
                         target_training_distance=round(d[obj], 4))
        else:   # swap
            scene = swap_scene(sample_scene(spec, rng))
            extra.update(layout=BASE_LAYOUT, swapped=list(SWAP_PAIR),
                         coinciding_layouts=coinciding_layouts(scene, obj))
        if invalid_reason(scene, goals(obj)) is None:
            return scene, text, extra
    raise LayoutCellError(f"{cell}/{task}: no valid scene for episode {i} in {MAX_RETRIES} draws")


def make_layout_episodes(cell: str, counts: dict[str, int], seed: int, image_size: int = 64,
                         control_hz: float = 20.0, physics_dt: float = 0.002,
                         min_distance: float = UNSEEN_MIN_DISTANCE) -> list[Episode]:
    """Every episode of one cell (module docstring), in plan order."""
    cache: dict = {}
    out = []
    try:
        for obj, i, info in _plan(cell, counts):
            scene, text, extra = _scene(cell, obj, i, info, seed, min_distance)
            state = initial_state(scene, image_size, control_hz, physics_dt, cache)
            out.append(Episode(
                suite=SUITE, task=task_name(obj), cell=cell, episode=i, counterfactual=COUNTERFACTUAL[cell],
                instruction=text, cell_instruction=text, source_instruction=instruction(obj),
                goals=goals(obj), source_goals=goals(obj), scene_json=scene.to_json(), init_state=state,
                image_size=int(image_size), control_hz=float(control_hz), physics_dt=float(physics_dt),
                seed=int(seed), protocol="fixed", info=extra))
    finally:
        if cache.get("env") is not None:
            cache["env"].close()
    return out
