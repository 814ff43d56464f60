"""One episode at a time in a kept env (:class:`EpisodeRunner`): the episode schedule
(reset, settle steps, policy steps executed chunk by chunk), termination, the choice events
(first grasp, first drawer pull, first gripper close) and the record of the terminal state
(success, source success, :func:`final_places`); see :mod:`ectlab.eval.rollout`."""
from __future__ import annotations

import json

import numpy as np

from ...sim import assets
from ...sim.env import ManipulationEnv
from ...sim.scene import AGENT_CAMERA
from ...tasks.predicates import all_hold, goal_status
from ..cells import Episode
from .config import RolloutConfig

SETTLE_ACTION = np.array([0, 0, 0, 0, 0, 0, -1.0])
FIRST_CLOSE_THRESHOLD = 0.0     # a commanded gripper value above this is a "close"
GRASP_LIFT = 0.02               # m an object touching a finger must rise above its start to count as grasped
PULL_TRAVEL = 0.03              # m of drawer travel that counts as the policy pulling a drawer


def _nearest_object(env: ManipulationEnv) -> tuple[str | None, float]:
    tcp = env.tcp_pos()
    best, name = float("inf"), None
    for o in env.scene.objects:
        t = assets.OBJECT_TYPES[o.type]
        p = env.body_pos(o.name) + np.array([0.0, 0.0, t.grasp_height * o.look.scale])
        d = float(np.linalg.norm(p - tcp))
        if d < best:
            best, name = d, o.name
    return name, best


def _finger_contacts(env: ManipulationEnv) -> set[int]:
    """Body ids in contact with either finger in the current state."""
    m, d = env.model, env.data
    fingers = {m.body("finger_left_link").id, m.body("finger_right_link").id}
    out = set()
    for i in range(d.ncon):
        c = d.contact[i]
        b1, b2 = int(m.geom_bodyid[c.geom1]), int(m.geom_bodyid[c.geom2])
        if b1 in fingers:
            out.add(b2)
        if b2 in fingers:
            out.add(b1)
    return out


def place_candidates(scene) -> list[tuple[str, tuple]]:
    """Every place an object can be released in ``scene``, as (name, goal template with the
    object slot ``None``): ``on:<plate|cabinet>``, ``in:<basket|cabinet drawer>``,
    ``at:<region>`` for the table regions."""
    from ...tasks.spec import REGIONS
    out = []
    for f in scene.fixtures:
        if f.type in ("plate", "cabinet"):
            out.append((f"on:{f.name}", ("on", None, f.name)))
        if f.type in ("basket", "cabinet"):
            out.append((f"in:{f.name}", ("in", None, f.name)))
    out += [(f"at:{r}", ("at", None, r)) for r in REGIONS]
    return out


def final_places(env: ManipulationEnv) -> dict[str, str | None]:
    """Where each object rests at the current state: the first place of :func:`place_candidates`
    whose predicate holds for it (at rest, released), else None."""
    from ...tasks.predicates import holds
    cands = place_candidates(env.scene)
    out = {}
    for o in env.scene.objects:
        out[o.name] = next((name for name, g in cands if holds(env, (g[0], o.name, g[2]))), None)
    return out


class EpisodeRunner:
    """Runs one episode at a time in an env it keeps (rebuilt only when the structure changes)."""

    def __init__(self, cfg: RolloutConfig):
        self.cfg = cfg
        self.env: ManipulationEnv | None = None
        self.ep: Episode | None = None

    def _env_for(self, ep: Episode) -> ManipulationEnv:
        size = self.cfg.image_size or ep.image_size
        scene = ep.scene
        env = self.env
        substeps = max(1, int(round(1.0 / (ep.control_hz * ep.physics_dt))))
        if (env is not None and env.image_size == size and env.same_structure(scene)
                and env.substeps == substeps and env.model.opt.timestep == ep.physics_dt):
            env.set_scene(scene)
        else:
            if env is not None:
                env.close()
            env = ManipulationEnv(scene, size, ep.control_hz, ep.physics_dt, render=True)
            self.env = env
        return env

    def start(self, ep: Episode, horizon: int, frames: int = 0, video: bool = False) -> dict:
        """Reset to the episode's initial state, run the settle steps; returns the first policy observation.
        ``frames``: agentview frames to keep, evenly spaced; ``video``: keep the agentview frame of
        every control step too."""
        self.ep, self.horizon = ep, int(horizon)
        env = self._env_for(ep)
        env.render_enabled = False
        env.reset()
        env.set_state(ep.init_state)
        self.t = 0
        self.policy_steps = 0
        self.first_success = None
        self.first_source = None
        self.first_close = (None, None, None)
        self.first_grasp = (None, None)
        self.first_pull = (None, None)
        m = env.model
        self._obj_bodies = {int(m.body(o.name).id): o.name for o in env.scene.objects}
        self._obj_z0 = {o.name: float(env.body_pos(o.name)[2]) for o in env.scene.objects}
        self._cabinets = [f.name for f in env.scene.fixtures if f.type == "cabinet"]
        self._slide0 = {c: env.joint_value(f"{c}_slide") for c in self._cabinets}
        self.traj: list[list[float]] = []
        self.obj_traj: dict[str, list[list[float]]] = {o.name: [] for o in env.scene.objects}
        self.n_calls = 0
        total = self.cfg.settle_steps + self.horizon
        self.frame_steps = (sorted({int(round(v)) for v in np.linspace(0, total, frames)}) if frames else [])
        self.frames: list[np.ndarray] = []
        self.video: list[np.ndarray] | None = [] if video else None
        self._sample()
        for _ in range(self.cfg.settle_steps):
            self._step(SETTLE_ACTION, policy=False)
        return self._observe()

    def _sample(self) -> None:
        env = self.env
        if self.t % self.cfg.record_every == 0 or self.t == self.cfg.settle_steps + self.horizon:
            p = env.tcp_pos()
            self.traj.append([float(p[0]), float(p[1]), float(p[2]), env.gripper_opening()])
            for name in self.obj_traj:
                q = env.body_pos(name)
                self.obj_traj[name].append([float(q[0]), float(q[1]), float(q[2])])
        strip = self.t in self.frame_steps
        if strip or self.video is not None:
            env.render_enabled = True
            img = env.render(AGENT_CAMERA)
            env.render_enabled = False
            if strip:
                self.frames.append(img)
            if self.video is not None:
                self.video.append(img)

    def _step(self, action: np.ndarray, policy: bool) -> None:
        env = self.env
        a = np.clip(np.asarray(action, dtype=float), -1.0, 1.0)
        if policy and self.first_close[0] is None and a[6] > FIRST_CLOSE_THRESHOLD:
            name, d = _nearest_object(env)
            self.first_close = (self.t, name, d)
        env.step(a, observe=False)     # the policy reads observations at chunk starts only (run)
        self.t += 1
        if policy:
            self.policy_steps += 1
            self._events()
        if self.t % self.cfg.check_every == 0:
            if self.first_success is None and all_hold(env, self.ep.goals):
                self.first_success = self.t
            if self.first_source is None and all_hold(env, self.ep.source_goals):
                self.first_source = self.t
        self._sample()

    def _events(self) -> None:
        """Choice events after a policy step: the first object grasped (touching a finger and
        lifted ``GRASP_LIFT`` above its start) and the first drawer pulled ``PULL_TRAVEL``."""
        env = self.env
        if self.first_grasp[0] is None:
            touching = _finger_contacts(env)
            for b, name in self._obj_bodies.items():
                if b in touching and env.body_pos(name)[2] > self._obj_z0[name] + GRASP_LIFT:
                    self.first_grasp = (self.t, name)
                    break
        if self.first_pull[0] is None:
            for c in self._cabinets:
                if env.joint_value(f"{c}_slide") - self._slide0[c] >= PULL_TRAVEL:
                    self.first_pull = (self.t, c)
                    break

    def observe(self) -> dict:
        """The current observation, both cameras rendered."""
        self.env.render_enabled = True
        obs = self.env.observe()
        self.env.render_enabled = False
        return obs

    _observe = observe

    @property
    def done(self) -> bool:
        if self.cfg.terminate_on_success and self.first_success is not None:
            return True
        return self.policy_steps >= self.horizon

    def run(self, actions: np.ndarray, n_exec: int) -> dict | None:
        """Execute up to ``n_exec`` actions of a chunk; the next observation, or None when done."""
        self.n_calls += 1
        chunk = np.asarray(actions, dtype=float).reshape(-1, 7)
        for a in chunk[:max(1, n_exec)]:
            if self.done:
                break
            self._step(a, policy=True)
        return None if self.done else self._observe()

    def finish(self) -> dict:
        env, ep = self.env, self.ep
        status = goal_status(env, ep.goals)
        src = goal_status(env, ep.source_goals)
        p = env.tcp_pos()
        rec = {
            "suite": ep.suite, "task": ep.task, "cell": ep.cell, "counterfactual": bool(ep.counterfactual),
            "episode": int(ep.episode), "episode_seed": int(ep.seed), "instruction": ep.instruction,
            "cell_instruction": ep.cell_instruction, "source_instruction": ep.source_instruction,
            "rule": ep.info.get("rule"), "goals": json.dumps([list(g) for g in ep.goals]),
            "success": bool(all(status)), "goal_status": [bool(s) for s in status],
            "source_success": bool(all(src)), "steps": int(self.t), "policy_steps": int(self.policy_steps),
            "settle_steps": int(self.cfg.settle_steps), "n_exec": int(self.cfg.n_exec),
            "first_success_step": self.first_success, "first_source_success_step": self.first_source,
            "final_ee_pos": [float(v) for v in p], "traj": self.traj, "traj_every": int(self.cfg.record_every),
            "objects_traj": json.dumps(self.obj_traj, sort_keys=True),
            "first_close_step": self.first_close[0], "first_close_object": self.first_close[1],
            "first_close_dist": self.first_close[2], "n_policy_calls": int(self.n_calls),
            "first_grasp_step": self.first_grasp[0], "first_grasp_object": self.first_grasp[1],
            "first_pull_step": self.first_pull[0], "first_pull_fixture": self.first_pull[1],
            "final_places": json.dumps(final_places(env), sort_keys=True), "scene_json": ep.scene_json,
        }
        if self.frame_steps:
            rec["_frames"] = self.frames
        if self.video is not None:
            rec["_video"] = self.video
        return rec

    def close(self) -> None:
        if self.env is not None:
            self.env.close()
            self.env = None
