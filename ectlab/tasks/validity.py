"""Validity geometry of scenes: footprints (:func:`object_radius`), the area an opened
drawer sweeps (:func:`drawer_sweep`) and the area beside it (:func:`beside_drawer`), why a
scene is invalid (:func:`invalid_reason`), and moving items (:func:`with_pos`).

The check every evaluation scene passes (the perturbation cells, :mod:`ectlab.eval.cells`,
which re-exports these names) and every counterpart's transformed scene
(:func:`ectlab.data.counterparts.scene_invalid_reason`).  It lives with the task specs rather
than in :mod:`ectlab.eval` so that the counterpart stage does not import the evaluation
package: its code digest (:mod:`ectlab.run.code_digest`), and with it every model trained on
counterparts, does not change with the evaluation code."""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..sim import assets
from ..sim.scene import PlacedFixture, PlacedObject, Scene
from .spec import WORKSPACE_X, WORKSPACE_Y

MIN_CLEARANCE = 0.01        # m between footprints (as in task sampling)
CABINET_MIN_X = 0.10        # cabinets further back are not reachable for the drawer pull
DRAWER_SIDE_MARGIN = 0.12   # m: an object picked after opening a drawer keeps this far beside its path
PUSH_MIN_REACH = 0.17       # m: a push must start at least this far (planar) from the robot base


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
    from .spec import REGIONS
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
    """A copy of ``scene`` with the items named in ``moves`` at the given planar positions."""
    fx = tuple(replace(f, pos=tuple(float(v) for v in moves[f.name])) if f.name in moves else f
               for f in scene.fixtures)
    ob = tuple(replace(o, pos=tuple(float(v) for v in moves[o.name])) if o.name in moves else o
               for o in scene.objects)
    return Scene(fx, ob, scene.environment)
