"""Generating a cell's episodes: the paired base scenes (:func:`base_scene`), a cell
applied to one (:func:`perturb`), the initial simulator state (:func:`initial_state`) and
the episodes of one task (:func:`make_episodes`) or of every task of a suite
(:func:`make_suite_cell`)."""
from __future__ import annotations

import numpy as np

from ...seeding import derive_seed
from ...sim.env import ManipulationEnv
from ...sim.scene import Scene
from ...tasks.spec import TaskSpec, sample_scene
from ...tasks.suites import get_task, task_names
from .episode import Episode, delivered_instruction
from .nuisance import apply_env, apply_id, apply_obj, apply_sem
from .registry import CELL_INFO, CELLS, CellError, Perturbed
from .swap import apply_swap
from .task import apply_task

MAX_RETRIES = 8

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
