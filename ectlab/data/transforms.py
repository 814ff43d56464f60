"""Scene and path transforms of the ECT data construction (paper Eq. ect_two_branch).

A :class:`Transform` is an optional mirror through the workspace centre followed by an
optional planar shift:

``mirror="x"``   front-back mirror: reflect x about the centre (x' = 2 c_x - x);
``mirror="y"``   left-right mirror: reflect y about the centre (y' = 2 c_y - y);
``mirror="xy"``  both, i.e. a 180-degree rotation about the vertical axis through the centre;
``shift``        (dx, dy) added to every object and fixture after the mirror.

The robot base is never moved or mirrored: only the scene (objects and fixtures) and
the planned TCP path change. Objects keep their type and appearance.

Scene map M_s: positions are reflected and shifted; headings are reflected
(yaw' = atan2(S_yy sin yaw, S_xx cos yaw)). Every object and fixture type is symmetric
under a reflection of its own y axis, so the reflected body equals the original body
under that proper rotation.

Path map M_a: waypoint positions are mapped like points; waypoint orientations are
conjugated, R' = S R S with S = diag(S_xx, S_yy, 1), so a top-down grasp stays
top-down; gripper commands and timing fields are kept.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, replace

import numpy as np

from ..sim.env import mat_to_quat, quat_to_mat
from ..sim.scene import Scene

MIRRORS = (None, "x", "y", "xy")


@dataclass(frozen=True)
class Transform:
    name: str
    mirror: str | None = None
    shift: tuple[float, float] = (0.0, 0.0)
    center: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self):
        if self.mirror not in MIRRORS:
            raise ValueError(f"transform {self.name!r}: mirror must be one of {MIRRORS}, got {self.mirror!r}")
        if len(self.shift) != 2 or len(self.center) != 2:
            raise ValueError(f"transform {self.name!r}: shift and center must be (x, y)")

    # ------------------------------------------------------------------ linear part
    @property
    def S(self) -> np.ndarray:
        """The 3x3 linear part: diag(sx, sy, 1)."""
        sx = -1.0 if self.mirror in ("x", "xy") else 1.0
        sy = -1.0 if self.mirror in ("y", "xy") else 1.0
        return np.diag([sx, sy, 1.0])

    @property
    def is_reflection(self) -> bool:
        return self.mirror in ("x", "y")

    def point(self, p) -> np.ndarray:
        """Map points (..., 2) or (..., 3)."""
        p = np.asarray(p, dtype=float)
        d = p.shape[-1]
        c = np.zeros(d)
        c[:2] = self.center
        s = np.zeros(d)
        s[:2] = self.shift
        return (p - c) * np.diag(self.S)[:d] + c + s

    def vector(self, v) -> np.ndarray:
        """Map displacement vectors (..., 3): the linear part only."""
        v = np.asarray(v, dtype=float)
        return v * np.diag(self.S)[: v.shape[-1]]

    def axial(self, w) -> np.ndarray:
        """Map axis-angle (pseudo)vectors (..., 3): det(S) * S w."""
        return float(np.linalg.det(self.S)) * self.vector(w)

    def yaw(self, yaw: float) -> float:
        sx, sy = self.S[0, 0], self.S[1, 1]
        return float(np.arctan2(sy * np.sin(yaw), sx * np.cos(yaw)))

    def rotation(self, r: np.ndarray) -> np.ndarray:
        return self.S @ np.asarray(r, dtype=float) @ self.S

    # ------------------------------------------------------------------ scene / path
    def scene(self, scene: Scene) -> Scene:
        fixtures = tuple(replace(f, pos=tuple(float(v) for v in self.point(f.pos)), yaw=self.yaw(f.yaw))
                         for f in scene.fixtures)
        objects = tuple(replace(o, pos=tuple(float(v) for v in self.point(o.pos)), yaw=self.yaw(o.yaw))
                        for o in scene.objects)
        return Scene(fixtures, objects, scene.environment)

    def waypoints(self, wps: np.ndarray) -> np.ndarray:
        """Map a (K, 12) waypoint array (ectlab.data.expert.WAYPOINT_FIELDS)."""
        out = np.array(wps, dtype=float, copy=True)
        out[:, 0:3] = self.point(out[:, 0:3])
        for k in range(len(out)):
            out[k, 3:7] = mat_to_quat(self.rotation(quat_to_mat(out[k, 3:7])))
        return out

    def to_json(self) -> str:
        return json.dumps({"name": self.name, "mirror": self.mirror, "shift": list(self.shift),
                           "center": list(self.center)}, sort_keys=True)

    @staticmethod
    def from_dict(d: dict, center=(0.0, 0.0)) -> "Transform":
        unknown = set(d) - {"name", "mirror", "shift"}
        if unknown:
            raise ValueError(f"transform {d.get('name', '?')!r}: unknown field(s) {sorted(unknown)}")
        return Transform(name=str(d["name"]), mirror=d.get("mirror"),
                         shift=tuple(float(v) for v in d.get("shift", (0.0, 0.0))),
                         center=tuple(float(v) for v in center))


def scene_distance(a: Scene, b: Scene) -> float:
    """Mean planar distance (m) over same-named objects and fixtures."""
    pa = {x.name: np.asarray(x.pos) for x in (*a.fixtures, *a.objects)}
    pb = {x.name: np.asarray(x.pos) for x in (*b.fixtures, *b.objects)}
    names = sorted(set(pa) & set(pb))
    return float(np.mean([np.linalg.norm(pa[n] - pb[n]) for n in names]))


