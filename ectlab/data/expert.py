"""The scripted expert: plans EEF waypoints from ground truth and tracks them.

A plan is a list of :class:`Waypoint` (TCP position, TCP orientation, gripper command,
speed, tolerance, hold). :class:`PathFollower` is the tracking controller at the path
level: each control step it commands the clipped displacement towards the current
waypoint and the rotation towards its orientation, and moves on once the TCP is within
tolerance (and the hold count is done). The same follower replays a transformed path in
a transformed scene (the counterpart stage), so a stored path is all a replay needs.

Plans are made stage by stage (a *stage* is one goal predicate: pick-and-place, open the
drawer, push) from the simulator's ground-truth poses just before the stage runs.
Seeded noise perturbs the grasp and release points and the approach heights.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..sim import assets
from ..sim.env import POS_SCALE, ROT_SCALE, ManipulationEnv, mat_to_quat, quat_to_mat, rotation_error

CARRY_Z = 0.27          # m, TCP height while carrying
APPROACH_DZ = 0.09      # m, pre-grasp height above the grasp point
GRIPPER_OPEN = -1.0
GRIPPER_CLOSED = 1.0
GRIPPER_HANDLE = 0.2    # partly open, so the fingers fit between handle and drawer face
TOP_DOWN = np.diag([1.0, -1.0, -1.0])   # TCP frame with approach axis pointing down


def top_down(yaw: float) -> np.ndarray:
    """Rotation of a top-down TCP whose fingers close along world (-sin yaw, cos yaw)."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ TOP_DOWN


@dataclass
class Waypoint:
    pos: np.ndarray          # (3,) TCP target position, world frame
    quat: np.ndarray         # (4,) TCP target orientation, wxyz
    gripper: float           # gripper command in [-1, 1]
    speed: float = 0.012     # m per control step (max)
    tol: float = 0.008       # m, position tolerance to move on
    hold: int = 0            # extra control steps to stay once reached
    max_steps: int = 120     # give up on this waypoint after this many steps

    def as_row(self) -> np.ndarray:
        return np.concatenate([self.pos, self.quat, [self.gripper, self.speed, self.tol,
                                                     self.hold, self.max_steps]])

    @staticmethod
    def from_row(row: np.ndarray) -> "Waypoint":
        r = np.asarray(row, dtype=float)
        return Waypoint(r[0:3].copy(), r[3:7].copy(), float(r[7]), float(r[8]), float(r[9]),
                        int(round(r[10])), int(round(r[11])))


WAYPOINT_FIELDS = ("x", "y", "z", "qw", "qx", "qy", "qz", "gripper", "speed", "tol", "hold", "max_steps")


class PathFollower:
    """Turns a waypoint list into 7-D actions, one control step at a time."""

    def __init__(self, waypoints: list[Waypoint]):
        self.waypoints = list(waypoints)
        self.index = 0
        self._held = 0
        self._steps = 0

    @property
    def done(self) -> bool:
        return self.index >= len(self.waypoints)

    def extend(self, waypoints: list[Waypoint]) -> None:
        self.waypoints.extend(waypoints)

    def action(self, env: ManipulationEnv) -> np.ndarray:
        """The action for this step (call :meth:`advance` after stepping)."""
        wp = self.waypoints[min(self.index, len(self.waypoints) - 1)]
        d = wp.pos - env.tcp_pos()
        n = np.linalg.norm(d)
        if n > wp.speed:
            d = d * (wp.speed / n)
        w = rotation_error(quat_to_mat(wp.quat), env.tcp_mat())
        wn = np.linalg.norm(w)
        max_rot = 0.8 * ROT_SCALE
        if wn > max_rot:
            w = w * (max_rot / wn)
        a = np.zeros(7)
        a[:3] = d / POS_SCALE
        a[3:6] = w / ROT_SCALE
        a[6] = wp.gripper
        return np.clip(a, -1.0, 1.0)

    def advance(self, env: ManipulationEnv) -> None:
        if self.done:
            return
        wp = self.waypoints[self.index]
        self._steps += 1
        reached = np.linalg.norm(wp.pos - env.tcp_pos()) < wp.tol
        if reached or self._steps >= wp.max_steps:
            if self._held >= wp.hold:
                self.index += 1
                self._held = 0
                self._steps = 0
            else:
                self._held += 1


# ----------------------------------------------------------------------------- planning
def _wp(pos, yaw, g, **kw) -> Waypoint:
    return Waypoint(np.asarray(pos, dtype=float), mat_to_quat(top_down(yaw)), float(g), **kw)


FINGER_REACH = 0.075     # m, from the TCP to the outer face of a fully open finger


def _clearance(env: ManipulationEnv, obj: str, yaw: float) -> float:
    """Smallest distance from the two open fingertips to any other object or fixture."""
    p = env.body_pos(obj)[:2]
    close_dir = np.array([-np.sin(yaw), np.cos(yaw)])
    tips = [p + FINGER_REACH * close_dir, p - FINGER_REACH * close_dir]
    best = np.inf
    for o in env.scene.objects:
        if o.name == obj:
            continue
        c = env.body_pos(o.name)[:2]
        r = assets.OBJECT_TYPES[o.type].footprint * o.look.scale
        best = min(best, *(np.linalg.norm(t - c) - r for t in tips))
    for f in env.scene.fixtures:
        c = env.body_pos(f.name)[:2]
        rot = env.body_mat(f.name)[:2, :2]
        half = np.asarray(assets.FIXTURE_TYPES[f.type].footprint)
        for t in tips:
            q = np.abs(rot.T @ (t - c)) - half        # signed box distance
            best = min(best, float(np.linalg.norm(np.maximum(q, 0.0)) + min(q.max(), 0.0)))
    return float(best)


def _grasp_yaw(env: ManipulationEnv, obj: str, otype: assets.ObjectType) -> float:
    """Yaw of a top-down grasp: fingers across the object's narrow side; for round and
    square objects, of the symmetric choices the one whose fingertips clear the
    neighbouring objects and fixtures most (ties keep the first)."""
    r = env.body_mat(obj)
    obj_yaw = float(np.arctan2(r[1, 0], r[0, 0]))
    # fingers close along the TCP's y axis (world (-sin, cos) of the yaw)
    base = obj_yaw + (np.pi / 2 if otype.close_along_x else 0.0)
    round_ = bool(otype.geoms) and otype.geoms[0][0] == "cylinder" and otype.name != "mug"
    if round_:
        cands = [0.0, np.pi / 2]
    elif otype.name == "cube":
        cands = [base, base + np.pi / 2]
    else:
        cands = [base]
    cands = [(c + np.pi / 2) % np.pi - np.pi / 2 for c in cands]   # gripper symmetric under pi
    scores = [_clearance(env, obj, c) for c in cands]
    return cands[int(np.argmax(np.round(scores, 4)))]


def plan_pick(env: ManipulationEnv, obj: str, rng: np.random.Generator, noise: float) -> list[Waypoint]:
    otype = assets.OBJECT_TYPES[env.scene.object(obj).type]
    k = env.scene.object(obj).look.scale
    p = env.body_pos(obj)
    yaw = _grasp_yaw(env, obj, otype)
    gxy = p[:2] + rng.normal(0.0, noise, 2) * 0.5
    gz = p[2] + max(otype.grasp_height * k, 0.024) + rng.normal(0.0, noise) * 0.3
    above = gz + APPROACH_DZ + abs(rng.normal(0.0, noise))
    return [
        _wp([gxy[0], gxy[1], max(above, p[2] + otype.height * k + 0.05)], yaw, GRIPPER_OPEN, speed=0.016, tol=0.015),
        _wp([gxy[0], gxy[1], gz], yaw, GRIPPER_OPEN, speed=0.008, tol=0.006, hold=1),
        _wp([gxy[0], gxy[1], gz], yaw, GRIPPER_CLOSED, speed=0.004, tol=0.006, hold=7),
        _wp([gxy[0], gxy[1], CARRY_Z], yaw, GRIPPER_CLOSED, speed=0.012, tol=0.02),
    ]


def plan_place(env: ManipulationEnv, obj: str, target_xy, surface_z: float,
               rng: np.random.Generator, noise: float) -> list[Waypoint]:
    """Carry the held ``obj`` over ``target_xy`` and release it just above ``surface_z``."""
    otype = assets.OBJECT_TYPES[env.scene.object(obj).type]
    k = env.scene.object(obj).look.scale
    # where the TCP sits relative to the object's base now that it is grasped
    offset = env.tcp_pos()[2] - env.body_pos(obj)[2]
    yaw = float(np.arctan2(env.tcp_mat()[1, 0], env.tcp_mat()[0, 0]))
    txy = np.asarray(target_xy, dtype=float) + rng.normal(0.0, noise, 2) * 0.5
    rz = surface_z + 0.015 + offset
    del otype, k
    return [
        _wp([txy[0], txy[1], CARRY_Z], yaw, GRIPPER_CLOSED, speed=0.014, tol=0.015),
        _wp([txy[0], txy[1], rz], yaw, GRIPPER_CLOSED, speed=0.008, tol=0.008, hold=1),
        _wp([txy[0], txy[1], rz], yaw, GRIPPER_OPEN, speed=0.004, tol=0.01, hold=6),
        _wp([txy[0], txy[1], min(max(CARRY_Z, rz + 0.05), 0.30)], yaw, GRIPPER_OPEN, speed=0.014, tol=0.015),
    ]


def plan_open_drawer(env: ManipulationEnv, cabinet: str, rng: np.random.Generator,
                     noise: float, pull: float = 0.17) -> list[Waypoint]:
    geo = assets.drawer_geometry()
    base = env.body_pos(cabinet)
    r = env.body_mat(cabinet)
    slide = env.joint_value(f"{cabinet}_slide")
    handle_local = np.array([geo["handle_x"] - slide, 0.0, geo["handle_z"]])
    h = base + r @ handle_local
    pull_dir = r @ np.array([-1.0, 0.0, 0.0])
    cab_yaw = float(np.arctan2(r[1, 0], r[0, 0]))
    yaw = cab_yaw + np.pi / 2                      # fingers close along the pull direction
    yaw = (yaw + np.pi / 2) % np.pi - np.pi / 2
    h = h + np.array([0.0, rng.normal(0.0, noise), 0.0])
    end = h + pull_dir * pull
    return [
        _wp(h + [0, 0, 0.1], yaw, GRIPPER_HANDLE, speed=0.016, tol=0.012),
        _wp(h, yaw, GRIPPER_HANDLE, speed=0.008, tol=0.006, hold=1),
        _wp(h, yaw, GRIPPER_CLOSED, speed=0.004, tol=0.006, hold=6),
        _wp(end, yaw, GRIPPER_CLOSED, speed=0.007, tol=0.01, max_steps=80),
        _wp(end, yaw, GRIPPER_HANDLE, speed=0.004, tol=0.01, hold=4),
        _wp(end + [0, 0, 0.14], yaw, GRIPPER_HANDLE, speed=0.012, tol=0.03),
    ]


PUSH_DONE = 0.02       # m, a push is not repeated once the object is this close


def plan_push(env: ManipulationEnv, obj: str, target_xy, rng: np.random.Generator,
              noise: float) -> list[Waypoint]:
    """Push ``obj`` along the table to ``target_xy`` with the closed fingers."""
    otype = assets.OBJECT_TYPES[env.scene.object(obj).type]
    k = env.scene.object(obj).look.scale
    p = env.body_pos(obj)
    tgt = np.asarray(target_xy, dtype=float) + rng.normal(0.0, noise, 2) * 0.3
    d = tgt - p[:2]
    dist = float(np.linalg.norm(d))
    if dist < PUSH_DONE:
        return []
    u = d / max(dist, 1e-9)
    # closed fingers side by side across the push direction (TCP y axis normal to u)
    yaw = float(np.arctan2(u[1], u[0]))
    yaw = (yaw + np.pi / 2) % np.pi - np.pi / 2
    back = otype.footprint * k + 0.035
    z = 0.03
    start = p[:2] - u * back
    end = tgt - u * (otype.grasp_width * k / 2 + 0.013)
    return [
        _wp([start[0], start[1], 0.16], yaw, GRIPPER_CLOSED, speed=0.016, tol=0.012),
        _wp([start[0], start[1], z], yaw, GRIPPER_CLOSED, speed=0.008, tol=0.006),
        _wp([end[0], end[1], z], yaw, GRIPPER_CLOSED, speed=0.006, tol=0.008, max_steps=100),
        _wp([end[0], end[1], 0.2], yaw, GRIPPER_CLOSED, speed=0.012, tol=0.03),
    ]


def plan_home(env: ManipulationEnv, start_pos: np.ndarray) -> list[Waypoint]:
    yaw = float(np.arctan2(env.tcp_mat()[1, 0], env.tcp_mat()[0, 0]))
    return [_wp(start_pos, yaw, GRIPPER_OPEN, speed=0.016, tol=0.03)]


# ----------------------------------------------------------------------------- stages
def _container_target(env: ManipulationEnv, fixture: str, obj: str, goals) -> np.ndarray:
    """Release point in a basket: its centre, or a slot along x when several go in."""
    c = env.body_pos(fixture)[:2]
    into = [g[1] for g in goals if g[0] == "in" and g[2] == fixture]
    if len(into) < 2:
        return c
    slot = into.index(obj)
    r = env.body_mat(fixture)[:2, :2]
    return c + r @ np.array([(-0.04, 0.0), (0.04, 0.0)][min(slot, 1)])


def _place_segment(goal: tuple, goals):
    kind, obj, fixture = goal

    def plan(env: ManipulationEnv, rng, noise, done):
        ftype = env.scene.fixture(fixture).type
        if ftype == "plate":
            return plan_place(env, obj, env.body_pos(fixture)[:2], assets.PLATE_TOP, rng, noise)
        if ftype == "basket":
            return plan_place(env, obj, _container_target(env, fixture, obj, goals), 0.008, rng, noise)
        if ftype == "cabinet" and kind == "on":
            return plan_place(env, obj, env.body_pos(fixture)[:2], assets.CABINET_TOP, rng, noise)
        if ftype == "cabinet" and kind == "in":
            from ..tasks.predicates import drawer_interior_world
            c, _ = drawer_interior_world(env, fixture)
            # the part of the drawer in front of the carcass
            r = env.body_mat(fixture)
            front = env.body_pos(fixture) + r @ np.array([-assets.CABINET_HALF[0], 0.0, 0.0])
            back = c + r @ np.array([-assets.DRAWER_INNER[0], 0.0, 0.0])
            target = (front + back) / 2
            return plan_place(env, obj, target[:2], c[2], rng, noise)
        raise ValueError(f"cannot place for goal {goal!r} on a {ftype}")
    return plan


def stage_segments(goal: tuple, goals=()) -> list:
    """The segments of one stage: callables ``(env, rng, noise, done) -> [Waypoint]``.

    Each segment is planned from the ground truth just before it runs (a place is
    planned once the object is in the hand).
    """
    kind = goal[0]
    if kind == "open":
        return [lambda env, rng, noise, done: plan_open_drawer(env, goal[1], rng, noise)]
    if kind == "at":
        from ..tasks.spec import REGIONS
        # closed loop: a second push corrects the first if it left the object off target
        push = lambda env, rng, noise, done: plan_push(env, goal[1], REGIONS[goal[2]][0], rng, noise)  # noqa: E731
        return [push, push]
    return [lambda env, rng, noise, done: plan_pick(env, goal[1], rng, noise), _place_segment(goal, goals)]


SETTLE_STEPS = 10         # control steps with the gripper open after the last waypoint


def dart_perturb(a: np.ndarray, rng: np.random.Generator, sigma: float) -> np.ndarray:
    """DART (Laskey et al. 2017): the action actually executed while collecting a demo.

    Gaussian noise of std ``sigma`` (action units; 1 unit = POS_SCALE m) is added to the
    translation components only, then clipped to [-1, 1]; rotation and gripper are kept.
    The stored label stays the expert's clean, corrective action, so the demos visit
    states off the nominal path together with the expert's way back.  ``sigma <= 0``
    returns ``a`` and draws nothing."""
    if sigma <= 0:
        return a
    out = np.array(a, dtype=float, copy=True)
    out[:3] = np.clip(out[:3] + rng.normal(0.0, sigma, 3), -1.0, 1.0)
    return out


def run_expert(env: ManipulationEnv, goals, rng: np.random.Generator, noise: float,
               max_steps: int = 900, on_step=None, action_noise: float = 0.0) -> dict:
    """Execute the expert for ``goals`` on a reset env.

    ``on_step(obs, action)`` is called before every step with the observation the
    action was chosen from (the expert's clean action). ``action_noise > 0`` executes
    :func:`dart_perturb` of it instead (DART). Returns a dict with the executed
    waypoints (K, 12), the number of steps, and the terminal goal status.
    """
    from ..tasks.predicates import goal_status
    obs = env.observe()
    executed: list[Waypoint] = []
    steps = 0
    done: list = []
    for goal in goals:
        for segment in stage_segments(goal, goals):
            wps = segment(env, rng, noise, done)
            executed.extend(wps)
            follower = PathFollower(wps)
            while not follower.done and steps < max_steps:
                a = follower.action(env)
                if on_step is not None:
                    on_step(obs, a)
                obs = env.step(dart_perturb(a, rng, action_noise))
                follower.advance(env)
                steps += 1
        done.append(goal)
    for _ in range(SETTLE_STEPS):
        if steps >= max_steps:
            break
        a = np.zeros(7)
        a[6] = executed[-1].gripper if executed else GRIPPER_OPEN
        if on_step is not None:
            on_step(obs, a)
        obs = env.step(a)
        steps += 1
    status = goal_status(env, goals)
    return {"waypoints": np.array([w.as_row() for w in executed]), "steps": steps,
            "goal_status": status, "success": bool(all(status)), "final_obs": obs}


def replay_path(env: ManipulationEnv, waypoints: np.ndarray, max_steps: int = 900,
                on_step=None) -> int:
    """Track a stored (possibly transformed) waypoint path open-loop in ``env``."""
    follower = PathFollower([Waypoint.from_row(r) for r in waypoints])
    obs = env.observe()
    steps = 0
    while not follower.done and steps < max_steps:
        a = follower.action(env)
        if on_step is not None:
            on_step(obs, a)
        obs = env.step(a)
        follower.advance(env)
        steps += 1
    for _ in range(SETTLE_STEPS):
        a = np.zeros(7)
        a[6] = follower.waypoints[-1].gripper if follower.waypoints else GRIPPER_OPEN
        if on_step is not None:
            on_step(obs, a)
        obs = env.step(a)
        steps += 1
    return steps
