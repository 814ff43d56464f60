"""Gymnasium environments: every task of every suite, registered on import.

``import ectlab.envs`` registers ``ectlab/<task>-v0`` for every task of
:data:`ectlab.tasks.suites.SUITES` (``ectlab/spatial_00-v0`` ... ``ectlab/long_09-v0``);
``gymnasium.make("ectlab.envs:ectlab/goal_03-v0")`` imports this module itself. Keyword
arguments of ``gymnasium.make`` go to :class:`~.task_env.EctlabTaskEnv` (``cell``,
``image_size``, ``horizon``, ``settle_steps``, ``protocol``, ``master_seed``,
``render_mode``, ...)::

    import gymnasium as gym
    import ectlab.envs  # noqa: F401  (registers the ids)

    env = gym.make("ectlab/spatial_00-v0", cell="swap", image_size=64)
    obs, info = env.reset(seed=0)              # obs["instruction"] is the delivered text
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
"""
from __future__ import annotations

import gymnasium as gym

from ..tasks.suites import SUITES, task_names
from .task_env import (INSTRUCTION_CHARSET, INSTRUCTION_MAX_LENGTH, EctlabTaskEnv, observation_space,
                       robot_bounds)

NAMESPACE = "ectlab"
VERSION = 0
ENTRY_POINT = "ectlab.envs.task_env:EctlabTaskEnv"


def env_id(task: str) -> str:
    """The registered id of a task: ``ectlab/<task>-v0``."""
    return f"{NAMESPACE}/{task}-v{VERSION}"


def env_ids(suite: str | None = None) -> list[str]:
    """Registered ids of one suite's tasks (every suite's if ``suite`` is None)."""
    return [env_id(t) for s in (SUITES if suite is None else (suite,)) for t in task_names(s)]


def register_all() -> list[str]:
    """Register every task (idempotent: ids already registered are left alone); returns the ids."""
    out = []
    for suite in SUITES:
        for task in task_names(suite):
            i = env_id(task)
            if i not in gym.registry:
                gym.register(id=i, entry_point=ENTRY_POINT, kwargs={"suite": suite, "task": task})
            out.append(i)
    return out


register_all()

__all__ = ["EctlabTaskEnv", "INSTRUCTION_CHARSET", "INSTRUCTION_MAX_LENGTH", "NAMESPACE", "env_id", "env_ids",
           "observation_space", "register_all", "robot_bounds"]
