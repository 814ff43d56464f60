"""Scripted reference rollouts: the expert's actions for chosen goals, planned in a chosen
scene and replayed open loop through :func:`ectlab.eval.rollout.evaluate`.

They give behaviour labels known answers (issue: behaviour labels): the expert executing
the episode's own goals in its own scene is ``correct``; the expert's source-task actions
planned in the episode's *base* scene (the training layout) and replayed in a swapped
scene is a pure source retrieval; another trained task's actions likewise an other-task
retrieval; zero actions a collapse.  Planning replays the evaluation schedule (reset,
initial state, ``settle_steps`` zero actions with the gripper open) before the expert
acts, so a plan made in the episode's own scene reproduces the expert's rollout exactly.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np

from ..data.expert import run_expert
from ..seeding import derive_seed
from ..sim.env import ManipulationEnv
from ..sim.scene import Scene
from .cells import Episode, base_scene, initial_state
from .rollout import SETTLE_ACTION

PLAN_MAX_STEPS = 900


def expert_plan(scene: Scene, state: np.ndarray | None, goals, settle_steps: int, seed: int,
                image_size: int = 64, control_hz: float = 20.0, physics_dt: float = 0.002) -> np.ndarray:
    """(T, 7) expert actions for ``goals`` in ``scene`` from ``state`` (None: the reset
    state), after ``settle_steps`` settle actions; deterministic given ``seed``."""
    env = ManipulationEnv(scene, image_size, control_hz, physics_dt, render=False)
    try:
        env.reset()
        if state is not None:
            env.set_state(state)
        for _ in range(settle_steps):
            env.step(SETTLE_ACTION)
        acts: list[np.ndarray] = []
        run_expert(env, [tuple(g) for g in goals], np.random.default_rng(seed), 0.0, max_steps=PLAN_MAX_STEPS,
                   on_step=lambda obs, a: acts.append(np.asarray(a, dtype=float).copy()))
    finally:
        env.close()
    return np.asarray(acts, dtype=float).reshape(-1, 7)


def plan_for_episode(ep: Episode, goals=None, scene: str = "episode", settle_steps: int = 10) -> np.ndarray:
    """Expert actions for ``goals`` (default: the episode's) planned in the episode's own scene
    (``scene="episode"``) or in its base training layout (``scene="base"``, the layout the
    ``id`` cell uses for the same episode index)."""
    from ..tasks.suites import get_task
    goals = ep.goals if goals is None else goals
    seed = derive_seed(ep.seed, "scripted", ep.key, scene)
    if scene == "episode":
        sc, state = ep.scene, ep.init_state
    elif scene == "base":
        sc = base_scene(get_task(ep.suite, ep.task), ep.seed, ep.episode)
        state = initial_state(sc, ep.image_size, ep.control_hz, ep.physics_dt, {})
    else:
        raise ValueError(f"scene must be 'episode' or 'base', got {scene!r}")
    return expert_plan(sc, state, goals, settle_steps, seed, ep.image_size, ep.control_hz, ep.physics_dt)


class ScriptedPolicy:
    """Replays a fixed action sequence per episode, open loop, in the rollout's chunks.

    ``plans``: {episode key: (T, 7) actions}; a missing key or an exhausted plan gives zero
    translation with the plan's last gripper command (open if none).  ``act(obs, texts,
    keys)`` -> (B, horizon, 7); row b's chunk starts at ``chunk_index * n_exec``, which
    must equal the rollout's ``n_exec``.
    """

    def __init__(self, plans: dict[str, np.ndarray], n_exec: int = 8, horizon: int = 16):
        self.plans = {k: np.asarray(v, dtype=float).reshape(-1, 7) for k, v in plans.items()}
        self.n_exec, self.horizon = int(n_exec), int(horizon)

    def act(self, obs: dict, texts: Sequence[str], keys=None) -> np.ndarray:
        if keys is None:
            raise ValueError("ScriptedPolicy needs the rollout's (episode key, chunk index) keys")
        out = np.zeros((len(texts), self.horizon, 7))
        out[:, :, 6] = -1.0
        for b, (key, chunk) in enumerate(keys):
            plan = self.plans.get(key)
            if plan is None or len(plan) == 0:
                continue
            start = int(chunk) * self.n_exec
            seg = plan[start:start + self.horizon]
            out[b, :len(seg)] = seg
            if len(seg) < self.horizon:
                out[b, len(seg):, 6] = plan[min(start + len(seg), len(plan)) - 1, 6]
        return out
