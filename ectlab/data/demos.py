"""Expert demonstrations in the robomimic / LIBERO HDF5 layout.

File layout (one file per task)::

    attrs: suite, task, instruction, env_args (JSON), total, n_demos,
           attempts, successes, seed, format_version
    data/demo_<i>/
        attrs: num_samples, instruction, suite, task, seed, attempt, scene (JSON), layout (JSON)
        obs/agentview_rgb    (T, H, W, 3) uint8
        obs/eye_in_hand_rgb  (T, H, W, 3) uint8
        obs/ee_pos (T, 3) f32, obs/ee_quat (T, 4) f32, obs/gripper_qpos (T, 1) f32,
        obs/joint_pos (T, 6) f32
        actions  (T, 7) f32 in [-1, 1]   action chosen from obs[t]
        states   (T, S) f64              full MuJoCo integration state at obs[t]
        rewards  (T,) f32                1 on the last step (the episode succeeded)
        dones    (T,) u1                 1 on the last step
        path/waypoints (K, 12) f64       the planned EEF path (see ectlab.data.expert.WAYPOINT_FIELDS)

Setting ``states[t]`` on an env built from ``scene`` and rendering reproduces
``obs/*[t]`` exactly (tested).
"""
from __future__ import annotations

import json
import os
import time
from pathlib import Path

import h5py
import numpy as np

from .. import __version__
from .expert import WAYPOINT_FIELDS, run_expert
from ..io import DemoFileError, as_str, demo_names, load_scene, open_demo_file  # noqa: F401 (re-exported)
from ..io.atomic import partial_path
from ..run.progress import Progress
from ..sim import env as env_mod
from ..sim.env import ManipulationEnv
from ..sim.scene import Scene
from ..tasks.spec import sample_scene, scene_to_dict
from ..tasks.suites import get_task

FORMAT_VERSION = 1
OBS_KEYS = ("agentview_rgb", "eye_in_hand_rgb", "ee_pos", "ee_quat", "gripper_qpos", "joint_pos")
IMAGE_KEYS = ("agentview_rgb", "eye_in_hand_rgb")
MAX_STEPS = 900




def env_args(suite: str, task: str, image_size: int, control_hz: float, physics_dt: float) -> dict:
    return {"suite": suite, "task": task, "image_size": int(image_size),
            "control_hz": float(control_hz), "physics_dt": float(physics_dt),
            "pos_scale": env_mod.POS_SCALE, "rot_scale": env_mod.ROT_SCALE,
            "action": "delta EEF position (3, world) / delta rotation axis-angle (3, world) / gripper "
                      "(-1 open, +1 closed); each in [-1, 1]"}


class EpisodeRecorder:
    """Collects (obs, action, state) per step, as ``run_expert``'s ``on_step`` callback."""

    def __init__(self, env: ManipulationEnv):
        self.env = env
        self.obs = {k: [] for k in OBS_KEYS}
        self.actions: list[np.ndarray] = []
        self.states: list[np.ndarray] = []

    def __call__(self, obs: dict, action: np.ndarray) -> None:
        for k in OBS_KEYS:
            self.obs[k].append(np.asarray(obs[k]))
        self.actions.append(np.asarray(action, dtype=np.float32))
        self.states.append(self.env.get_state())

    def __len__(self) -> int:
        return len(self.actions)


# Compression of the image and state datasets: deflate (zlib) at level 1.  Not LZF: liblzf
# leaves its hash table uninitialised (INIT_HTAB 0), so the same pixels compress to
# different bytes depending on what the process did before (measured: the same demos
# written after other tasks' demos differed in size by a few bytes); deflate is
# deterministic, 20% smaller here, and about 0.1 ms per 64 px frame slower to write.
COMPRESSION = {"compression": "gzip", "compression_opts": 1}


def write_demo(grp: h5py.Group, rec: EpisodeRecorder, waypoints: np.ndarray, attrs: dict) -> None:
    T = len(rec)
    obs = grp.create_group("obs")
    for k in OBS_KEYS:
        arr = np.stack(rec.obs[k])
        if k in IMAGE_KEYS:
            obs.create_dataset(k, data=arr.astype(np.uint8), chunks=(1,) + arr.shape[1:], **COMPRESSION)
        else:
            obs.create_dataset(k, data=arr.astype(np.float32))
    grp.create_dataset("actions", data=np.stack(rec.actions).astype(np.float32))
    grp.create_dataset("states", data=np.stack(rec.states), **COMPRESSION)
    rewards = np.zeros(T, np.float32)
    rewards[-1] = 1.0
    dones = np.zeros(T, np.uint8)
    dones[-1] = 1
    grp.create_dataset("rewards", data=rewards)
    grp.create_dataset("dones", data=dones)
    path = grp.create_group("path")
    wp = path.create_dataset("waypoints", data=np.asarray(waypoints, dtype=np.float64))
    wp.attrs["fields"] = json.dumps(list(WAYPOINT_FIELDS))
    grp.attrs["num_samples"] = T
    for k, v in attrs.items():
        grp.attrs[k] = v


def collect_demos(out_path: str | os.PathLike, spec, label: str, *, n_demos: int, max_attempts: int, seed: int,
                  waypoint_noise: float, image_size: int, control_hz: float, physics_dt: float,
                  action_noise: float = 0.0, demo_attrs: dict, file_attrs: dict) -> dict:
    """The demo-collection loop of :func:`generate_demos` and
    :func:`ectlab.layout_study.demos.generate_layout_demos`: run the expert on scenes drawn
    from ``spec`` until ``n_demos`` successes (or ``max_attempts``) and write the file.

    Attempt ``a`` draws everything (layout, waypoint noise) from
    ``np.random.default_rng([seed, a])``.  Every demo's attrs are ``demo_attrs`` then
    seed, attempt, action_noise, scene, layout and goals; the file's attrs are
    ``file_attrs`` then env_args, total, n_demos, attempts, successes, seed,
    format_version, ectlab_version, failures and goals.  The file is written to
    ``<out>.partial`` and renamed when complete; too few successes rename it to
    ``<out>.failed`` and raise RuntimeError (``label`` names the file in messages and the
    progress bar).  Returns attempts, successes, lengths (of the kept demos) and seconds."""
    t0 = time.time()
    out = Path(out_path)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = partial_path(out)
    env = None
    attempts = successes = 0
    failures: list[dict] = []
    lengths: list[int] = []
    goals_json = json.dumps([list(g) for g in spec.goals])
    suite, task = file_attrs["suite"], file_attrs["task"]
    with h5py.File(tmp, "w") as f, Progress(f"demos {label}", total=n_demos, unit="demo") as bar:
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
            result = run_expert(env, spec.goals, rng, waypoint_noise, max_steps=MAX_STEPS, on_step=rec,
                                action_noise=action_noise)
            attempts += 1
            bar.set_postfix(f"attempts={attempts}")
            if not result["success"]:
                failures.append({"attempt": attempts - 1, "goal_status": result["goal_status"],
                                 "steps": result["steps"]})
                continue
            write_demo(data.create_group(f"demo_{successes}"), rec, result["waypoints"], {
                **demo_attrs, "seed": int(seed), "attempt": attempts - 1, "action_noise": float(action_noise),
                "scene": scene.to_json(), "layout": json.dumps(scene_to_dict(scene), sort_keys=True),
                "goals": goals_json,
            })
            lengths.append(len(rec))
            successes += 1
            bar.update()
        f.attrs.update({
            **file_attrs,
            "env_args": json.dumps(env_args(suite, task, image_size, control_hz, physics_dt), sort_keys=True),
            "total": int(sum(lengths)), "n_demos": successes, "attempts": attempts,
            "successes": successes, "seed": int(seed), "format_version": FORMAT_VERSION,
            "ectlab_version": __version__, "failures": json.dumps(failures), "goals": goals_json,
        })
    if env is not None:
        env.close()
    if successes < n_demos:
        os.replace(tmp, out.with_name(out.name + ".failed"))
        raise RuntimeError(f"{label}: the expert succeeded in only {successes} of {attempts} "
                           f"attempts (needed {n_demos}); see {out.name}.failed")
    os.replace(tmp, out)
    return {"attempts": attempts, "successes": successes, "lengths": lengths, "seconds": round(time.time() - t0, 1)}


def generate_demos(out_path: str, suite: str, task: str, n_demos: int, max_attempts: int,
                   seed: int, layout_noise: float, waypoint_noise: float, image_size: int,
                   control_hz: float, physics_dt: float, action_noise: float = 0.0) -> dict:
    """Run the expert until ``n_demos`` successes (or ``max_attempts``) and write the file
    (:func:`collect_demos`).

    Attempt ``a`` draws everything (layout, waypoint noise) from
    ``np.random.default_rng([seed, a])``, so the same arguments give identical files.
    The file is written to a temporary name and renamed when complete.
    ``action_noise > 0`` collects DART demos (:func:`ectlab.data.expert.dart_perturb`): the
    executed action is perturbed, the stored action is the expert's correction.
    """
    spec = get_task(suite, task).with_noise(layout_noise)
    r = collect_demos(out_path, spec, f"{suite}/{task}", n_demos=n_demos, max_attempts=max_attempts, seed=seed,
                      waypoint_noise=waypoint_noise, image_size=image_size, control_hz=control_hz,
                      physics_dt=physics_dt, action_noise=action_noise,
                      demo_attrs={"instruction": spec.instruction, "suite": suite, "task": task},
                      file_attrs={"suite": suite, "task": task, "instruction": spec.instruction})
    return {"suite": suite, "task": task, "attempts": r["attempts"], "successes": r["successes"],
            "success_rate": r["successes"] / max(r["attempts"], 1), "mean_length": float(np.mean(r["lengths"])),
            "seconds": r["seconds"]}


# ----------------------------------------------------------------------------- reading
# open_demo_file, demo_names, load_scene, DemoFileError: ectlab.io (re-exported above)


def demo_stats_table(paths):
    """Per-task expert statistics: suite, task, attempts, successes, success_rate, mean_length."""
    import pandas as pd
    rows = []
    for p in paths:
        with open_demo_file(p) as f:
            names = demo_names(f)
            lengths = [int(f["data"][n].attrs["num_samples"]) for n in names]
            att, suc = int(f.attrs["attempts"]), int(f.attrs["successes"])
            rows.append({"suite": as_str(f.attrs["suite"]), "task": as_str(f.attrs["task"]),
                         "attempts": att, "successes": suc,
                         "success_rate": round(suc / att, 4) if att else float("nan"),
                         "mean_length": round(float(np.mean(lengths)), 1) if lengths else float("nan")})
    return pd.DataFrame(rows, columns=["suite", "task", "attempts", "successes", "success_rate", "mean_length"])
