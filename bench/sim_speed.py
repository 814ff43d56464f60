"""Simulator speed: env control steps per second vs raw physics + rendering.

Prints, for one scene of each suite:
  env      ManipulationEnv.step (IK tracking controller, physics substeps, forward,
           proprioception, both cameras rendered) per second;
  raw      the same number of physics substeps plus the same two renders per
           control step, driven directly through MuJoCo, per second;
  ratio    env time / raw time (target <= 1.25: the env adds at most 25%).
Env and raw runs alternate, and the best of ``--rounds`` is reported for each.
Then the estimated time to generate the default demonstrations, and the cost of setting
up rendering for a new scene (a renderer for its model and the first frame):
``mujoco.Renderer`` (a GL context per renderer) against ectlab's
``SharedContextRenderer`` (one GL context per thread), with their ratio.

Usage:  python bench/sim_speed.py [--steps 300] [--image-size 64]
"""
from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from ectlab.sim.env import ManipulationEnv  # noqa: E402
from ectlab.sim.scene import AGENT_CAMERA, WRIST_CAMERA  # noqa: E402
from ectlab.tasks.spec import sample_scene  # noqa: E402
from ectlab.tasks.suites import SUITES, load_suite  # noqa: E402


def bench_env(scene, steps: int, size: int) -> float:
    env = ManipulationEnv(scene, image_size=size, render=True)
    env.reset()
    rng = np.random.default_rng(0)
    actions = rng.uniform(-0.3, 0.3, (steps, 7))
    env.step(actions[0])                       # warm up the renderer
    t = time.perf_counter()
    for a in actions:
        env.step(a)
    dt = time.perf_counter() - t
    env.close()
    return steps / dt


def bench_raw(scene, steps: int, size: int) -> float:
    env = ManipulationEnv(scene, image_size=size, render=False)
    env.reset()
    m, d = env.model, env.data
    r = mujoco.Renderer(m, size, size)
    r.update_scene(d, camera=AGENT_CAMERA)
    r.render()
    t = time.perf_counter()
    for _ in range(steps):
        mujoco.mj_step(m, d, nstep=env.substeps)
        for cam in (AGENT_CAMERA, WRIST_CAMERA):
            r.update_scene(d, camera=cam)
            r.render()
    dt = time.perf_counter() - t
    r.close()
    return steps / dt


def bench_setup(scenes, size: int) -> tuple[float, float]:
    """CPU-ms per scene to make a renderer and draw its first frame: (mujoco.Renderer, shared)."""
    from ectlab.sim.render import SharedContextRenderer
    envs = [ManipulationEnv(s, image_size=size, render=False) for s in scenes]
    for e in envs:
        e.reset()
    out = []
    for make in (lambda m: mujoco.Renderer(m, size, size), lambda m: SharedContextRenderer(m, size, size)):
        c = time.process_time()
        for e in envs:
            r = make(e.model)
            r.update_scene(e.data, AGENT_CAMERA)
            r.render()
            r.close()
        out.append((time.process_time() - c) / len(envs) * 1e3)
    return out[0], out[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--image-size", type=int, default=64)
    ap.add_argument("--rounds", type=int, default=3,
                    help="alternate env / raw measurements this many times; report the best of each")
    args = ap.parse_args()
    print(f"control steps per second, both cameras at {args.image_size}px, {args.steps} steps")
    print(f"{'suite':<8} {'env/s':>8} {'raw/s':>8} {'ratio':>6}")
    ratios, env_rates = [], []
    for suite in SUITES:
        spec = load_suite(suite)[0]
        scene = sample_scene(spec, np.random.default_rng(0))
        e = r = 0.0
        for _ in range(args.rounds):      # interleaved, best of N: robust to other load
            e = max(e, bench_env(scene, args.steps, args.image_size))
            r = max(r, bench_raw(scene, args.steps, args.image_size))
        ratios.append(r / e)
        env_rates.append(e)
        print(f"{suite:<8} {e:8.0f} {r:8.0f} {r / e:6.2f}")
    print(f"mean ratio env/raw time: {np.mean(ratios):.2f}  (target <= 1.25)")
    steps = 40 * 50 * 160        # default: 40 tasks x 50 demos x ~160 steps
    rate = float(np.mean(env_rates))
    print(f"default demos (~{steps} steps): ~{steps / rate / 60:.1f} min on one core, "
          f"~{steps / rate / 120:.1f} min with -j2 (expert planning and HDF5 writing excluded)")
    scenes = [sample_scene(spec, np.random.default_rng(i)) for suite in SUITES for i, spec in
              enumerate(load_suite(suite)[:4])]
    bench_setup(scenes[:1], args.image_size)          # the thread's shared context, made once
    base, shared = bench_setup(scenes, args.image_size)
    print(f"rendering set-up per new scene ({len(scenes)} scenes), CPU-ms: mujoco.Renderer {base:.1f}, "
          f"SharedContextRenderer {shared:.1f}, ratio {base / shared:.1f}x")


if __name__ == "__main__":
    main()
