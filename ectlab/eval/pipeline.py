"""The evaluation stage as the workflow runs it: stored episodes -> oracle check, and
trained checkpoints -> per-episode records."""
from __future__ import annotations

from pathlib import Path

from .cells import load_episodes
from .oracle import run_oracle
from .rollout import FlowPolicyAdapter, RolloutConfig, evaluate, load_policy_checked, write_records


def delivered_texts(episode_files) -> list[str]:
    """Every instruction text the stored episodes deliver to a policy."""
    return sorted({e.instruction for p in episode_files for e in load_episodes(p)})


def oracle_rows(episode_files) -> list[dict]:
    """Run the instruction-parsing oracle on every stored episode (no rendering)."""
    rows = []
    for p in episode_files:
        env = None
        for ep in load_episodes(p):
            from ..sim.env import ManipulationEnv
            if env is None or not env.same_structure(ep.scene):
                if env is not None:
                    env.close()
                env = ManipulationEnv(ep.scene, ep.image_size, ep.control_hz, ep.physics_dt, render=False)
            r = run_oracle(ep, env=env)
            rows.append({"suite": ep.suite, "task": ep.task, "cell": ep.cell, "episode": ep.episode,
                         "success": bool(r["success"]), "parse_matches": bool(r.get("parse_matches")),
                         "steps": int(r["steps"])})
        if env is not None:
            env.close()
    return rows


def oracle_table(rows):
    import pandas as pd
    df = pd.DataFrame(rows)
    order = {"spatial": 0, "object": 1, "goal": 2, "long": 3}
    cells = ["id", "sem", "obj", "swap", "task", "env"]
    out = (df.groupby(["suite", "cell"]).agg(n=("success", "size"), successes=("success", "sum"),
                                             parsed=("parse_matches", "sum"))
             .reset_index())
    out["rate"] = (out.successes / out.n).round(4)
    out = out.sort_values(["suite", "cell"], key=lambda c: c.map(order) if c.name == "suite"
                          else c.map({k: i for i, k in enumerate(cells)}))
    return out.reset_index(drop=True)


def evaluate_model(*, policy_path: str, episode_files, embeddings: str, out_path: str, model_info: dict,
                   n_envs: int, n_exec: int, settle_steps: int, horizon: dict | int | None,
                   terminate_on_success: bool = True,
                   torch_threads: int, seed: int) -> dict:
    """Roll out one checkpoint on the stored episodes of one suite; write the parquet records."""
    from ..language import load_embeddings
    from ..training.train import load_policy
    policy = load_policy_checked(policy_path, lambda p: load_policy(p, use_ema=True))
    adapter = FlowPolicyAdapter(policy, embeddings=load_embeddings(embeddings), seed=seed)
    eps = [e for p in episode_files for e in load_episodes(p)]
    cfg = RolloutConfig(horizon=horizon, n_exec=n_exec, settle_steps=settle_steps, n_envs=n_envs,
                        terminate_on_success=bool(terminate_on_success),
                        torch_threads=torch_threads)
    records = evaluate(adapter, eps, cfg, model_info=model_info)
    write_records(records, out_path)
    n = len(records)
    return {"episodes": n, "success_rate": sum(r["success"] for r in records) / max(n, 1),
            "out": str(Path(out_path))}


def model_filmstrips(*, policy_path: str, episode_files, embeddings: str, out_dir: str,
                     episode_ids=(0,), n_frames: int = 8, n_exec: int = 8, settle_steps: int = 10,
                     horizon: dict | int | None = None, terminate_on_success: bool = True,
                     torch_threads: int = 1, seed: int = 0) -> list[str]:
    """Filmstrips (agent-view frames of one rollout, left to right) of one model on the
    stored episodes with the given ids, every task and cell: ``out_dir/<suite>_<task>_<cell>_ep<k>.png``.
    Same rollout settings and noise as :func:`evaluate_model`, so a strip shows the rollout
    that the records score."""
    from ..language import load_embeddings
    from ..training.train import load_policy
    from .rollout import save_filmstrips
    policy = load_policy_checked(policy_path, lambda p: load_policy(p, use_ema=True))
    adapter = FlowPolicyAdapter(policy, embeddings=load_embeddings(embeddings), seed=seed)
    eps = [e for p in episode_files for e in load_episodes(p)]
    cfg = RolloutConfig(horizon=horizon, n_exec=n_exec, settle_steps=settle_steps, n_envs=8,
                        terminate_on_success=bool(terminate_on_success), torch_threads=torch_threads)
    paths = save_filmstrips(adapter, eps, out_dir, episode_ids=tuple(episode_ids), n_frames=n_frames, cfg=cfg)
    return [str(p) for p in paths]


def label_model_suite(*, records_path: str, demo_files, out_path: str, max_per_task: int | None = 20,
                      metric: str = "euclid") -> dict:
    """Automatic behaviour labels (ectlab.eval.labels) of one model's records on one suite,
    against that suite's training demonstrations."""
    import pandas as pd

    from .labels import DemoBank, label_records
    from .rollout import read_records
    records = read_records(records_path)
    bank = DemoBank.from_files(list(demo_files), max_per_task=max_per_task)
    df = label_records(records, bank, metric=metric)
    Path(out_path).parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(str(out_path) + ".partial")
    df.to_parquet(tmp, index=False)
    tmp.replace(out_path)
    return {"episodes": len(df), "labels": pd.Series(df.coarse_label).value_counts().to_dict()}


def label_share_table(label_files):
    """Share of each coarse label per suite x arch x method x scale x cell (pooled over
    seeds and episodes), with Wilson 95% intervals (ectlab.stats.wilson)."""
    import pandas as pd

    from ..stats import wilson
    from .labels import COARSE_LABELS
    df = pd.concat([pd.read_parquet(p) for p in label_files], ignore_index=True)
    rows = []
    keys = ["suite", "arch", "method", "scale", "cell"]
    for k, g in df.groupby(keys, sort=False):
        n = len(g)
        for lab in COARSE_LABELS:
            c = int((g.coarse_label == lab).sum())
            p, lo, hi = wilson(c, n)
            rows.append(dict(zip(keys, k), label=lab, k=c, n=n, share=round(p, 4), lo=round(lo, 4), hi=round(hi, 4)))
    return pd.DataFrame(rows)
