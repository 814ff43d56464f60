"""Expert demonstrations of the layout study: one HDF5 file per (task, layout).

Files are in the layout of :mod:`ectlab.demos` (robomimic / LIBERO), so the training code
reads them unchanged; each file's attrs and every demo's attrs also carry ``layout_name``
(one of :data:`~ectlab.layout_study.family.LAYOUT_NAMES`).  Every demo is a run of the
scripted expert (:func:`ectlab.expert.run_expert`) in a scene drawn from the layout's own
spec (:func:`~ectlab.layout_study.family.layout_spec`): the mirrored layouts are
demonstrated directly, not constructed.  Attempt ``a`` draws everything from
``np.random.default_rng([seed, a])``, so the same arguments give identical files.
"""
from __future__ import annotations

import json
import os
import time
from pathlib import Path

import h5py
import numpy as np

from .. import __version__
from ..demos import FORMAT_VERSION, MAX_STEPS, EpisodeRecorder, env_args, write_demo
from ..expert import run_expert
from ..seeding import derive_seed
from ..sim.env import ManipulationEnv
from ..tasks.spec import sample_scene, scene_to_dict
from .family import LAYOUT_NAMES, SUITE, layout_spec, task_object


def demo_seed(seed: int, task: str, layout: str) -> int:
    """The seed of one (task, layout) file, derived from the master seed."""
    return derive_seed(seed, "layout-demos", task, layout)


def generate_layout_demos(out_path: str | os.PathLike, task: str, layout: str, n_demos: int, max_attempts: int,
                          seed: int, waypoint_noise: float, image_size: int, control_hz: float,
                          physics_dt: float) -> dict:
    """Run the expert in ``layout`` until ``n_demos`` successes (or ``max_attempts``) and write
    the file atomically; too few successes leave ``<out>.failed`` and raise RuntimeError."""
    if layout not in LAYOUT_NAMES:
        raise KeyError(f"unknown layout {layout!r}; known: {list(LAYOUT_NAMES)}")
    if int(n_demos) < 1:
        raise ValueError(f"{task}/{layout}: n_demos must be >= 1, got {n_demos}")
    spec = layout_spec(task_object(task), layout)
    t0 = time.time()
    out = Path(out_path)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".partial")
    env = None
    attempts = successes = 0
    failures, lengths = [], []
    goals_json = json.dumps([list(g) for g in spec.goals])
    with h5py.File(tmp, "w") as f:
        data = f.create_group("data")
        while successes < n_demos and attempts < max_attempts:
            rng = np.random.default_rng([int(seed), attempts])
            scene = sample_scene(spec, rng)
            if env is None or not env.same_structure(scene):
                env = ManipulationEnv(scene, image_size, control_hz, physics_dt, render=True)
            else:
                env.set_scene(scene)
            env.reset()
            rec = EpisodeRecorder(env)
            result = run_expert(env, spec.goals, rng, waypoint_noise, max_steps=MAX_STEPS, on_step=rec)
            attempts += 1
            if not result["success"]:
                failures.append({"attempt": attempts - 1, "goal_status": result["goal_status"],
                                 "steps": result["steps"]})
                continue
            write_demo(data.create_group(f"demo_{successes}"), rec, result["waypoints"], {
                "instruction": spec.instruction, "suite": SUITE, "task": task, "layout_name": layout,
                "seed": int(seed), "attempt": attempts - 1, "action_noise": 0.0,
                "scene": scene.to_json(), "layout": json.dumps(scene_to_dict(scene), sort_keys=True),
                "goals": goals_json,
            })
            lengths.append(len(rec))
            successes += 1
        f.attrs.update({
            "suite": SUITE, "task": task, "instruction": spec.instruction, "layout_name": layout,
            "env_args": json.dumps(env_args(SUITE, task, image_size, control_hz, physics_dt), sort_keys=True),
            "total": int(sum(lengths)), "n_demos": successes, "attempts": attempts,
            "successes": successes, "seed": int(seed), "format_version": FORMAT_VERSION,
            "ectlab_version": __version__, "failures": json.dumps(failures), "goals": goals_json,
        })
    if env is not None:
        env.close()
    if successes < n_demos:
        os.replace(tmp, out.with_name(out.name + ".failed"))
        raise RuntimeError(f"{task}/{layout}: the expert succeeded in only {successes} of {attempts} "
                           f"attempts (needed {n_demos}); see {out.name}.failed")
    os.replace(tmp, out)
    return {"task": task, "layout": layout, "attempts": attempts, "successes": successes,
            "mean_length": float(np.mean(lengths)), "seconds": round(time.time() - t0, 1)}
