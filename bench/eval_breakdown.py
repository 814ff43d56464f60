"""Evaluation cost breakdown: where one episode's time goes, against the physical limit.

Rolls a trained checkpoint out on stored episodes with :func:`ectlab.eval.rollout.evaluate`
(in this process, ``workers=0``) and attributes the wall time, exclusively (a timed call
nested in another is charged to the inner one), to:

  setup        building envs and renderers (``ManipulationEnv``, ``SharedContextRenderer``:
               an MjrContext per model in the thread's one GL context) and moving a kept
               env to the next episode's scene (``set_scene``): paid once per env slot and
               job, or once per episode
  physics      ``mujoco.mj_step`` (the control substeps, and the reset's settling)
  render       ``ManipulationEnv.render`` (agent + wrist camera: update_scene, render, copy)
  controller   the rest of ``ManipulationEnv.step`` and ``set_state`` / ``reset``: the IK
               iterations (mj_kinematics, mj_comPos, mj_jacSite, a 6x6 solve), mj_forward
  obs          ``ManipulationEnv.proprio`` (observation assembly: TCP pose, quaternion, joints)
  checks       goal predicates every step (``all_hold``), choice events, trajectory samples
  vision       the policy's observation tokenizer (both camera encoders, language, proprio)
  prefix       the rest of ``encode`` (prefix transformer / backbone)
  euler        ``velocity`` over the K Euler steps (action expert / DiT head)
  adapter      the rest of ``FlowPolicyAdapter.act`` (tensors, noise generators, embeddings)
  lockstep     everything else (runner and lockstep Python, batching the observations)

The physical limit is physics + render: the raw ``mj_step`` and camera renders of the same
steps. The ratio printed is episode cost / (physics + render); the issue's target is <= 1.5.

Usage: python bench/eval_breakdown.py [--checkpoint DIR] [--episodes FILE] [--n 8]
       [--n-envs 8] [--renderer shared|mujoco]
"""
from __future__ import annotations

import argparse
import os
import time
from collections import defaultdict
from contextlib import contextmanager

os.environ.setdefault("MUJOCO_GL", "egl")

COMPONENTS = ("setup", "physics", "render", "controller", "obs", "checks", "vision", "prefix", "euler", "adapter",
              "lockstep")


class Profiler:
    """Exclusive time per component, from wrapped callables (a stack of open timers); ``clock``
    is ``time.process_time`` (CPU seconds of this process, the default: robust to other jobs on
    the cores) or ``time.perf_counter`` (wall)."""

    def __init__(self, clock=time.process_time):
        self.clock = clock
        self.t = defaultdict(float)
        self.calls = defaultdict(int)
        self.stack: list[list] = []     # [name, start, child time]

    def wrap(self, name, fn):
        prof = self

        def wrapped(*a, **k):
            t0 = prof.clock()
            prof.stack.append([name, t0, 0.0])
            try:
                return fn(*a, **k)
            finally:
                _, s, child = prof.stack.pop()
                dt = prof.clock() - s
                prof.t[name] += dt - child
                prof.calls[name] += 1
                if prof.stack:
                    prof.stack[-1][2] += dt
        wrapped.__wrapped__ = fn
        return wrapped


@contextmanager
def patched(prof: Profiler, policy):
    """Wrap the simulator, runner and policy functions named in the module docstring."""
    import mujoco

    from ectlab.eval.rollout import runner as runner_mod
    from ectlab.sim import env as env_mod
    E = env_mod.ManipulationEnv
    R = runner_mod.EpisodeRunner
    saved = []

    def sub(obj, attr, name):
        fn = getattr(obj, attr)
        saved.append((obj, attr, fn))
        setattr(obj, attr, prof.wrap(name, fn))

    sub(env_mod.mujoco, "mj_step", "physics")
    sub(env_mod, "SharedContextRenderer", "setup")
    for a in ("__init__", "set_scene", "close"):
        sub(E, a, "setup")
    sub(R, "_env_for", "setup")
    for a in ("render",):
        sub(E, a, "render")
    for a in ("step", "set_state", "reset"):
        sub(E, a, "controller")
    sub(E, "proprio", "obs")
    for a in ("_events", "_sample"):
        sub(R, a, "checks")
    sub(runner_mod, "all_hold", "checks")
    sub(runner_mod, "goal_status", "checks")
    pol = policy.policy
    tok = pol.tokenizer
    saved.append((tok, "forward", tok.forward))
    tok.forward = prof.wrap("vision", tok.forward)
    saved.append((pol, "encode", pol.encode))
    pol.encode = prof.wrap("prefix", pol.encode)
    saved.append((pol, "velocity", pol.velocity))
    pol.velocity = prof.wrap("euler", pol.velocity)
    saved.append((policy, "act", policy.act))
    policy.act = prof.wrap("adapter", policy.act)
    try:
        yield
    finally:
        for obj, attr, fn in reversed(saved):
            if isinstance(obj, type) or obj is env_mod.mujoco or obj is runner_mod:
                setattr(obj, attr, fn)
            else:
                try:
                    delattr(obj, attr)      # instance attribute: back to the class's
                except AttributeError:
                    setattr(obj, attr, fn)
        del mujoco


def load(checkpoint: str, embeddings: str, seed: int = 0):
    from ectlab.eval.pipeline import _embedding_table
    from ectlab.eval.rollout import FlowPolicyAdapter, load_policy_checked
    from ectlab.training.checkpoint import load_policy
    pol = load_policy_checked(checkpoint, lambda p: load_policy(p, use_ema=True))
    return FlowPolicyAdapter(pol, embeddings=_embedding_table(embeddings), seed=seed)


def profile(adapter, eps, cfg, clock=time.process_time) -> tuple[dict, float, float, list]:
    """(exclusive time per component, total time on ``clock``, wall seconds, records)."""
    from ectlab.eval.rollout import evaluate
    prof = Profiler(clock)
    with patched(prof, adapter):
        w0, t0 = time.perf_counter(), clock()
        recs = evaluate(adapter, eps, cfg)
        total, wall = clock() - t0, time.perf_counter() - w0
    prof.t["lockstep"] = total - sum(v for k, v in prof.t.items() if k != "lockstep")
    return dict(prof.t), total, wall, recs


def report(label: str, t: dict, wall: float, n_eps: int, steps: int, real: float | None = None) -> float:
    """Print the table; returns the steady-state ratio (without setup) episode / (physics + render)."""
    limit = t.get("physics", 0) + t.get("render", 0)
    print(f"\n{label}: {n_eps} episodes, {steps} control steps, {wall:.2f} s on the clock"
          + (f", {real:.2f} s wall" if real is not None else ""))
    print(f"  {'component':<11} {'ms/episode':>11} {'share':>6}")
    for k in COMPONENTS:
        v = t.get(k, 0.0)
        print(f"  {k:<11} {1e3 * v / n_eps:11.1f} {v / wall:6.1%}")
    steady = wall - t.get("setup", 0.0)
    print(f"  {'total':<11} {1e3 * wall / n_eps:11.1f}")
    print(f"  physical limit (physics + render) {1e3 * limit / n_eps:.1f} ms/episode; ratio episode / limit = "
          f"{wall / limit:.2f} with setup, {steady / limit:.2f} without (target <= 1.5)")
    return steady / limit


class MujocoRenderer:
    """``mujoco.Renderer`` behind :class:`ectlab.sim.render.SharedContextRenderer`'s interface."""

    def __init__(self, model, height: int, width: int):
        import mujoco
        self.r = mujoco.Renderer(model, height, width)

    def update_scene(self, data, camera) -> None:
        self.r.update_scene(data, camera=camera)

    def render(self):
        return self.r.render().copy()

    def close(self) -> None:
        self.r.close()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    root = "results"     # run from the repository root (or pass the paths)
    ap.add_argument("--checkpoint", default=f"{root}/first_step_study/fs_aux_early5/prefix_standard_seed0")
    ap.add_argument("--embeddings", default=f"{root}/language/embeddings.npz")
    ap.add_argument("--episodes", default=f"{root}/episodes/goal/id.hdf5")
    ap.add_argument("--n", type=int, default=8, help="episodes (the first n of the file)")
    ap.add_argument("--n-envs", type=int, default=8)
    ap.add_argument("--n-exec", type=int, default=8)
    ap.add_argument("--horizon", type=int, default=None)
    ap.add_argument("--torch-threads", type=int, default=1)
    ap.add_argument("--json", default=None, help="also write the figures and a digest of the records here")
    ap.add_argument("--clock", choices=("cpu", "wall"), default="cpu",
                    help="cpu: this process's CPU time (default; robust to a busy machine); wall: perf_counter")
    ap.add_argument("--renderer", choices=("shared", "mujoco"), default="shared",
                    help="shared: ectlab's SharedContextRenderer (what the env uses); mujoco: a "
                         "mujoco.Renderer (a GL context per env) in its place, the baseline")
    args = ap.parse_args()
    import torch

    if args.renderer == "mujoco":
        from ectlab.sim import env as env_mod
        env_mod.SharedContextRenderer = MujocoRenderer

    from ectlab.eval.cells import load_episodes
    from ectlab.eval.rollout import RolloutConfig
    torch.set_num_threads(args.torch_threads)
    adapter = load(args.checkpoint, args.embeddings)
    eps = load_episodes(args.episodes)[:args.n]
    cfg = RolloutConfig(horizon=args.horizon, n_exec=args.n_exec, n_envs=args.n_envs)
    print(f"checkpoint {args.checkpoint} ({adapter.policy.cfg.arch}); episodes {args.episodes} [:{args.n}]; "
          f"n_envs {args.n_envs}, n_exec {args.n_exec}, torch threads {torch.get_num_threads()}, "
          f"cpus {os.cpu_count()}, load {os.getloadavg()[0]:.2f}")
    clock = time.process_time if args.clock == "cpu" else time.perf_counter
    t, total, wall, recs = profile(adapter, eps, cfg, clock)
    steps = sum(r["steps"] for r in recs)
    report(f"breakdown ({args.clock} clock)", t, total, len(recs), steps, wall)
    print(f"  success {sum(r['success'] for r in recs)}/{len(recs)}")
    if args.json:
        import hashlib
        import json
        import pickle
        digest = hashlib.sha256(pickle.dumps([sorted(r.items()) for r in recs])).hexdigest()
        with open(args.json, "w") as f:
            json.dump({"t": t, "total": total, "wall": wall, "episodes": len(recs), "steps": steps,
                       "success": [bool(r["success"]) for r in recs], "records_sha256": digest,
                       "records": [{k: v for k, v in r.items() if not k.startswith("_")} for r in recs]}, f,
                      default=str)


if __name__ == "__main__":
    main()
