"""The layout-study task family: four objects, one basket, four mirrored layouts.

Paper App. H.1: a box and four objects (coke can, coffee can, milk candy, purple cube)
at fixed positions (the *original* layout), and three counterfactual layouts that mirror
the arrangement front to back (x-mirror), left to right (y-mirror) or both (xy-mirror),
"so the same instruction requires a different reach in each".  The analog here:

==========  ==========  =============================================================
object      sim type    role in the paper's setup
==========  ==========  =============================================================
``can``     can (red)   the coke can (a Swap can)
``jar``     jar         the coffee can (a Swap can; white in the attribute and
                        unseen-object cells)
``carton``  carton      the milk candy
``cube``    cube        the purple cube (purple here too)
==========  ==========  =============================================================

The container is the basket fixture (the simulator's ``box`` is an object type, so the
"box" of the paper is the basket here).  Instruction (one task per object):
``"pick up the <object> and put it in the basket"``; paraphrase (the paper's):
``"pick the <object> and place it into the basket"``.

Layouts: :data:`LAYOUTS` maps a name to the :class:`ectlab.data.transforms.Transform` that
makes it from the base arrangement (mirrors through the workspace centre (0, 0); no
shift is needed: every mirrored layout passes the evaluation scenes' validity check
:func:`ectlab.eval.cells.invalid_reason` at its nominal poses and at the corners of the
placement noise, tested).  The can and the jar sit at y-mirror images of each other and
the basket on the mirror axis, so the Swap cell (can and jar exchanged in the original
layout) coincides, for either target, with the ``mirror_y`` layout
(:func:`coinciding_layouts`): the companions of the Swap cell are trained without it.

Demonstrations of every layout are made by the scripted expert in that layout
(:mod:`.demos`), never constructed.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..sim.scene import Scene
from ..tasks.spec import TaskSpec, sample_scene
from ..data.transforms import Transform

SUITE = "layout"
BASKET = "basket"
OBJECTS = ("can", "jar", "carton", "cube")
#: name -> (sim type, colour override or None, base-layout position (x, y) in m)
BASE_OBJECTS: dict[str, tuple[str, str | None, tuple[float, float]]] = {
    "can": ("can", None, (-0.10, 0.17)),
    "jar": ("jar", None, (-0.10, -0.17)),
    "carton": ("carton", None, (0.06, 0.24)),
    "cube": ("cube", "purple", (0.02, -0.27)),
}
BASE_BASKET = (0.14, 0.0)
BASE_LAYOUT = "original"
LAYOUTS: dict[str, Transform] = {
    "original": Transform("original"),
    "mirror_x": Transform("mirror_x", mirror="x"),       # front to back
    "mirror_y": Transform("mirror_y", mirror="y"),       # left to right
    "mirror_xy": Transform("mirror_xy", mirror="xy"),    # both
}
LAYOUT_NAMES = tuple(LAYOUTS)
NOISE = 0.02            # m, half-width of the uniform object placement noise (as the LIBERO-analog suites)
FIXTURE_NOISE = 0.01    # m, for the basket
SWAP_PAIR = ("can", "jar")
ATTRIBUTE_COLOUR = "white"   # the white coffee can / the white box of the attribute cells
UNSEEN_OBJECT = "jar"        # the object whose white version is the unseen object
#: The evaluation cells (:mod:`.cells`); named here so that the budgets and models
#: (:mod:`.budgets`) need not import the episode code, which imports :mod:`ectlab.eval`.
LAYOUT_CELLS = ("id", "sem", "attribute", "unseen_pos", "unseen_obj_pos", "swap")


def task_name(obj: str) -> str:
    """Task name of one object's pick-and-place task, e.g. ``layout_can``."""
    if obj not in OBJECTS:
        raise KeyError(f"layout study has no object {obj!r}; known: {list(OBJECTS)}")
    return f"{SUITE}_{obj}"


TASKS = tuple(task_name(o) for o in OBJECTS)


def task_object(task: str) -> str:
    """The object of a task name (inverse of :func:`task_name`)."""
    obj = task[len(SUITE) + 1:] if task.startswith(SUITE + "_") else ""
    if obj not in OBJECTS:
        raise KeyError(f"not a layout-study task: {task!r}; known: {list(TASKS)}")
    return obj


def instruction(obj: str) -> str:
    return f"pick up the {BASE_OBJECTS[obj][0]} and put it in the basket"


def paraphrase(obj: str) -> str:
    """The paraphrase cell's wording (paper: "pick the [object] and place it into the box")."""
    return f"pick the {BASE_OBJECTS[obj][0]} and place it into the basket"


def goals(obj: str) -> tuple[tuple, ...]:
    return (("in", obj, BASKET),)


def _base_dict(obj: str) -> dict:
    objs = []
    for name, (typ, colour, pos) in BASE_OBJECTS.items():
        d = {"name": name, "type": typ, "pos": pos}
        if colour is not None:
            d["color"] = colour
        objs.append(d)
    return {"suite": SUITE, "name": task_name(obj), "instruction": instruction(obj),
            "fixtures": [{"name": BASKET, "type": "basket", "pos": BASE_BASKET}],
            "objects": objs, "goals": list(goals(obj)), "noise": NOISE, "fixture_noise": FIXTURE_NOISE}


def layout_spec(obj: str, layout: str) -> TaskSpec:
    """The task spec of ``obj``'s task in ``layout``: the base arrangement's nominal poses
    mapped by the layout's transform (positions and headings), the same noise."""
    if layout not in LAYOUTS:
        raise KeyError(f"unknown layout {layout!r}; known: {list(LAYOUT_NAMES)}")
    base = TaskSpec.from_dict(_base_dict(obj))
    t = LAYOUTS[layout]
    fixtures = tuple(replace(f, pos=tuple(float(v) for v in t.point(f.pos)), yaw=t.yaw(f.yaw))
                     for f in base.fixtures)
    objects = tuple(replace(o, pos=tuple(float(v) for v in t.point(o.pos)), yaw=t.yaw(o.yaw))
                    for o in base.objects)
    spec = replace(base, fixtures=fixtures, objects=objects, tags=(f"layout={layout}",))
    spec.validate()
    return spec


def nominal_positions(layout: str) -> dict[str, tuple[float, float]]:
    """Entity (objects and the basket) -> nominal planar position in ``layout``."""
    spec = layout_spec(OBJECTS[0], layout)
    out = {f.name: tuple(f.pos) for f in spec.fixtures}
    out.update({o.name: tuple(o.pos) for o in spec.objects})
    return out


def nominal_scene(layout: str) -> Scene:
    """The layout's scene at its nominal poses (no noise)."""
    spec = layout_spec(OBJECTS[0], layout).with_noise(0.0)
    spec = replace(spec, yaw_noise=0.0)
    return sample_scene(spec, np.random.default_rng(0))


def corner_scenes(layout: str) -> list[Scene]:
    """The layout with every entity moved to one of the four corners of its placement noise
    square (each entity the same corner), for validity checks at the noise's extremes."""
    base = nominal_scene(layout)
    out = []
    for sx in (-1.0, 1.0):
        for sy in (-1.0, 1.0):
            fx = tuple(replace(f, pos=(f.pos[0] + sx * FIXTURE_NOISE, f.pos[1] + sy * FIXTURE_NOISE))
                       for f in base.fixtures)
            ob = tuple(replace(o, pos=(o.pos[0] + sx * NOISE, o.pos[1] + sy * NOISE)) for o in base.objects)
            out.append(Scene(fx, ob, base.environment))
    return out


def coinciding_layouts(scene: Scene, target: str, layouts=LAYOUT_NAMES, tol: float = 0.08) -> list[str]:
    """Training layouts whose nominal target-object and basket positions are both within
    ``tol`` m of ``scene``'s: layouts in which the configuration that ``scene`` asks of the
    target (reach the target here, release it there) was demonstrated."""
    tp = np.asarray(scene.object(target).pos)
    bp = np.asarray(scene.fixture(BASKET).pos)
    out = []
    for name in layouts:
        nom = nominal_positions(name)
        if (np.linalg.norm(tp - nom[target]) <= tol and np.linalg.norm(bp - nom[BASKET]) <= tol):
            out.append(name)
    return out


def swap_scene(base: Scene, pair=SWAP_PAIR) -> Scene:
    """``base`` with the planar positions of the two objects of ``pair`` exchanged (headings kept)."""
    a, b = base.object(pair[0]), base.object(pair[1])
    objects = tuple(replace(o, pos=b.pos) if o.name == a.name else replace(o, pos=a.pos) if o.name == b.name else o
                    for o in base.objects)
    return Scene(base.fixtures, objects, base.environment)
