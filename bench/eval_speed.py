"""Evaluation speed: episodes per second, vectorized vs one env at a time.

Runs the same policy on the same episodes three ways with :func:`ectlab.eval.rollout.evaluate`:

  sequential   n_envs=1, workers=0      one env at a time, one policy call per env and chunk
  vectorized   n_envs=N, workers=0      N envs in lockstep, one batched policy call per chunk
  vec+workers  n_envs=N, workers=W      the N envs spread over W subprocesses

and prints episodes/s of each and the ratio to sequential (target >= 3x on 2 cores), and
whether the three gave identical records.

Policies (``--policy``):
  mlp    a small randomly initialised torch MLP over proprio + per-camera image means
         (deterministic; about 0.1 M parameters);
  flow   the project's flow-matching policy (``--arch`` prefix / cross) randomly
         initialised, through FlowPolicyAdapter (10 Euler steps, per-episode noise;
         instruction embeddings are fixed random vectors, so MiniLM is not loaded);
  a checkpoint path via ``--checkpoint`` (loaded with load_policy_checked) overrides both.

``--breakdown [args]`` instead runs ``bench/eval_breakdown.py`` (one episode's cost split into
physics, rendering, controller, checks, policy inference and overhead against the physical
limit physics + render, on a trained checkpoint and stored episodes; its ``--help`` lists the
arguments).

Usage:  python bench/eval_speed.py [--policy mlp|flow] [--episodes 16] [--n-envs 8]
        [--workers 2] [--horizon 120] [--n-exec 8] [--image-size 64] [--torch-threads N]
        [--checkpoint PATH]

On a machine whose cores are busy, torch's default intra-op threads make small forwards
very slow (tens of ms; ``--torch-threads 1`` avoids it), which inflates the benefit of
batching; report the thread setting with the numbers.
"""
from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402


class MLPPolicy:
    """Randomly initialised MLP: [proprio (14), image means (6)] -> an (H, 7) chunk (tanh)."""

    def __init__(self, horizon: int = 16, hidden: int = 256, seed: int = 0):
        import torch
        torch.manual_seed(seed)
        self.h = horizon
        self.net = torch.nn.Sequential(torch.nn.Linear(20, hidden), torch.nn.GELU(),
                                       torch.nn.Linear(hidden, hidden), torch.nn.GELU(),
                                       torch.nn.Linear(hidden, horizon * 7)).eval()

    def act(self, obs, texts):
        import torch
        b = len(texts)
        prop = np.concatenate([obs[k] for k in ("ee_pos", "ee_quat", "gripper_qpos", "joint_pos")], axis=1)
        img = np.concatenate([obs[k].reshape(b, -1, 3).mean(1) / 255.0
                              for k in ("agentview_rgb", "eye_in_hand_rgb")], axis=1)
        x = torch.as_tensor(np.concatenate([prop, img], axis=1), dtype=torch.float32)
        with torch.no_grad():
            y = torch.tanh(self.net(x)).reshape(b, self.h, 7).numpy()
        return y * np.array([0.5, 0.5, 0.5, 0.1, 0.1, 0.1, 1.0])


def flow_policy(arch: str, image_size: int, seed: int = 0):
    import torch
    from ectlab.eval.rollout import FlowPolicyAdapter
    from ectlab.policy import PolicyConfig, make_policy
    torch.manual_seed(seed)
    pol = make_policy(PolicyConfig(arch=arch, image_size=image_size)).eval()

    def embed(texts):
        from ectlab.seeding import derive_seed
        return np.stack([np.random.default_rng(derive_seed(0, t)).normal(size=384).astype(np.float32) for t in texts])
    return FlowPolicyAdapter(pol, embed=embed, seed=seed)


def episodes(n: int, image_size: int):
    from ectlab.eval.cells import make_episodes
    tasks = ["goal_01", "goal_03", "goal_04", "goal_07"]
    cells = ["id", "swap", "task", "sem"]
    out, k = [], 0
    while len(out) < n:
        t, c = tasks[k % len(tasks)], cells[(k // len(tasks)) % len(cells)]
        out += make_episodes("goal", t, c, 1, 0, image_size=image_size, start=k // (len(tasks) * len(cells)))
        k += 1
    return out[:n]


def run(policy, eps, n_envs, workers, horizon, n_exec):
    from ectlab.eval.rollout import RolloutConfig, evaluate
    cfg = RolloutConfig(horizon=horizon, n_exec=n_exec, settle_steps=10, n_envs=n_envs, workers=workers)
    t = time.perf_counter()
    recs = evaluate(policy, eps, cfg, model_info={"arch": "bench", "method": "none", "scale": 1, "seed": 0})
    return recs, time.perf_counter() - t


def main() -> None:
    import sys
    if "--breakdown" in sys.argv[1:]:
        sys.argv.remove("--breakdown")
        sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
        import eval_breakdown
        return eval_breakdown.main()
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--policy", choices=("mlp", "flow"), default="mlp")
    ap.add_argument("--arch", choices=("prefix", "cross"), default="prefix")
    ap.add_argument("--checkpoint", default=None)
    ap.add_argument("--episodes", type=int, default=16)
    ap.add_argument("--n-envs", type=int, default=8)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--horizon", type=int, default=120)
    ap.add_argument("--n-exec", type=int, default=8)
    ap.add_argument("--image-size", type=int, default=64)
    ap.add_argument("--torch-threads", type=int, default=0, help="torch intra-op threads (0: torch's default)")
    args = ap.parse_args()

    import torch
    if args.torch_threads:
        torch.set_num_threads(args.torch_threads)
    from ectlab.eval.rollout import load_policy_checked
    if args.checkpoint:
        pol_seq = pol_vec = load_policy_checked(args.checkpoint)
        name = f"checkpoint {args.checkpoint}"
    elif args.policy == "mlp":
        pol_seq = pol_vec = MLPPolicy()
        name = "random MLP over proprio + image means"
    else:
        pol_seq = pol_vec = flow_policy(args.arch, args.image_size)
        name = f"random-init flow policy ({args.arch})"
    eps = episodes(args.episodes, args.image_size)
    print(f"policy: {name}; torch threads {torch.get_num_threads()}; cpus {os.cpu_count()}")
    print(f"{len(eps)} episodes (goal suite), horizon {args.horizon} + 10 settle steps, n_exec {args.n_exec}, "
          f"{args.image_size}px")
    run(pol_vec, eps[:1], 1, 0, 8, args.n_exec)                    # warm-up (imports, allocator)
    base, t_seq = run(pol_seq, eps, 1, 0, args.horizon, args.n_exec)
    vec, t_vec = run(pol_vec, eps, args.n_envs, 0, args.horizon, args.n_exec)
    rows = [("sequential", 1, 0, t_seq), ("vectorized", args.n_envs, 0, t_vec)]
    same = [base == vec]
    if args.workers > 0:
        wrk, t_wrk = run(pol_vec, eps, args.n_envs, args.workers, args.horizon, args.n_exec)
        rows.append(("vec+workers", args.n_envs, args.workers, t_wrk))
        same.append(base == wrk)
    print(f"{'mode':<12} {'n_envs':>6} {'workers':>7} {'seconds':>8} {'eps/s':>7} {'ratio':>6}")
    for mode, n, w, t in rows:
        print(f"{mode:<12} {n:>6} {w:>7} {t:8.2f} {len(eps) / t:7.3f} {t_seq / t:6.2f}")
    best = max(t_seq / t for *_, t in rows)
    print(f"best ratio vectorized / sequential: {best:.2f}x (target >= 3x)")
    print(f"records identical across modes: {all(same)} (a batched float forward may differ from a "
          f"single-row one in the last bit, which can change a trajectory)")


if __name__ == "__main__":
    main()
