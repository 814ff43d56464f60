"""The evaluation stage as the workflow runs it: stored episodes -> oracle check, and
trained checkpoints -> per-episode records."""
from __future__ import annotations

from pathlib import Path

from ..io import delivered_texts  # noqa: F401  (re-exported: it lives in the I/O layer)
from .cells import load_episodes
from .oracle import run_oracle
from .rollout import FlowPolicyAdapter, RolloutConfig, evaluate, load_policy_checked, write_records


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
    """The oracle table of per-episode oracle rows (:func:`ectlab.eval.oracle.oracle_summary`)."""
    from .oracle import oracle_summary
    return oracle_summary(rows)


def _embedding_table(paths) -> dict:
    from ..language.embeddings import load_embeddings
    table: dict = {}
    for p in [paths] if isinstance(paths, (str, Path)) else list(paths):
        table.update(load_embeddings(p))
    return table


class BrokenCellError(RuntimeError):
    """An evaluation cell the oracle cannot solve (the message names suite, cell and rate)."""


def check_oracle(table, min_rate: float) -> None:
    """Raise :class:`BrokenCellError` naming every suite x cell whose oracle success rate is
    below ``min_rate`` (paper App. B: a cell the oracle cannot solve is broken, not hard)."""
    bad = table[table.rate < min_rate]
    if len(bad):
        items = ", ".join(f"{r.suite}/{r.cell} {int(r.successes)}/{int(r.n)} ({r.rate:.0%})" for r in bad.itertuples())
        raise BrokenCellError(f"oracle success below {min_rate:.0%} in: {items}; these cells are broken "
                              "(see results/tables/oracle_check.md and the episode generators in ectlab.eval.cells)")


def evaluate_model(*, policy_path: str, episode_files, embeddings: str, out_path: str, model_info: dict,
                   n_envs: int, n_exec: int, settle_steps: int, horizon: dict | int | None,
                   terminate_on_success: bool = True,
                   torch_threads: int, seed: int) -> dict:
    """Roll out one checkpoint on the stored episodes of one suite; write the parquet records.
    ``embeddings``: one embeddings file or several (merged)."""
    from ..training.checkpoint import load_policy
    policy = load_policy_checked(policy_path, lambda p: load_policy(p, use_ema=True))
    adapter = FlowPolicyAdapter(policy, embeddings=_embedding_table(embeddings), seed=seed)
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
                     torch_threads: int = 1, seed: int = 0, video: bool = True,
                     video_size: int = 256) -> list[str]:
    """Filmstrips (agent-view frames of one rollout, left to right) of one model on the
    stored episodes with the given ids, every task and cell: ``out_dir/<suite>_<task>_<cell>_ep<k>.png``,
    and with ``video`` the same rollout as an mp4 beside it (``.mp4``: every control step at
    the control rate, at least ``video_size`` px; :mod:`ectlab.eval.video`).
    Same rollout settings and noise as :func:`evaluate_model`, so a strip shows the rollout
    that the records score."""
    from ..language.embeddings import load_embeddings
    from ..training.checkpoint import load_policy
    from .rollout import save_filmstrips
    policy = load_policy_checked(policy_path, lambda p: load_policy(p, use_ema=True))
    adapter = FlowPolicyAdapter(policy, embeddings=load_embeddings(embeddings), seed=seed)
    eps = [e for p in episode_files for e in load_episodes(p)]
    cfg = RolloutConfig(horizon=horizon, n_exec=n_exec, settle_steps=settle_steps, n_envs=8,
                        terminate_on_success=bool(terminate_on_success), torch_threads=torch_threads)
    paths = save_filmstrips(adapter, eps, out_dir, episode_ids=tuple(episode_ids), n_frames=n_frames, cfg=cfg,
                            video=bool(video), video_size=int(video_size))
    return [str(p) for p in paths]


def label_model_suite(*, records_path: str, demo_files, out_path: str, max_per_task: int | None = 20,
                      metric: str = "euclid", trained_tasks=None) -> dict:
    """Automatic behaviour labels (ectlab.eval.labels) of one model's records on one suite,
    against that suite's training demonstrations (``trained_tasks``: the demonstrated tasks
    whose choices count as other-task retrieval; default every task of the suite)."""
    import pandas as pd

    from .labels import label_records
    from .trajectories import DemoBank
    from .rollout import read_records
    records = read_records(records_path)
    bank = DemoBank.from_files(list(demo_files), max_per_task=max_per_task)
    df = label_records(records, bank, metric=metric,
                       trained_tasks=list(trained_tasks) if trained_tasks is not None else None)
    Path(out_path).parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(str(out_path) + ".partial")
    df.to_parquet(tmp, index=False)
    tmp.replace(out_path)
    return {"episodes": len(df), "labels": pd.Series(df.coarse_label).value_counts().to_dict()}


LABEL_KEYS = ["suite", "arch", "method", "scale", "cell"]


def _rounded(rows: list[dict], decimals: int = 4) -> list[dict]:
    return [{**r, "share": round(r["share"], decimals), "lo": round(r["lo"], decimals),
             "hi": round(r["hi"], decimals)} for r in rows]


def label_share_table(label_files, alpha: float = 0.05):
    """Share of each coarse label per suite x arch x method x scale x cell (pooled over
    seeds and episodes), with ``1 - alpha`` Wilson intervals
    (:func:`ectlab.eval.labels.label_share_rows`, the computation the paper table
    ``label_shares`` shares)."""
    import pandas as pd

    from .labels import label_share_rows
    df = pd.concat([pd.read_parquet(p) for p in label_files], ignore_index=True)
    return pd.DataFrame(_rounded(label_share_rows(df, LABEL_KEYS, alpha=alpha)))


def label_threeway_table(label_files, cells=("swap", "task"), alpha: float = 0.05):
    """The paper's three-way summary (Table threeway_human) of the choice labels on the
    counterfactual cells' failures and successes: per suite x arch x method x scale x cell,
    the share that follows the changed requirement (correct + near_correct), is
    retrieval-like (source + other-task retrieval) or collapses, ``1 - alpha`` Wilson intervals."""
    import pandas as pd

    from .choice_labels import THREEWAY_LABELS
    from .labels import label_share_rows
    df = pd.concat([pd.read_parquet(p) for p in label_files], ignore_index=True)
    df = df[df.cell.isin(list(cells)) & df.threeway.notna()]
    rows = label_share_rows(df, LABEL_KEYS, column="threeway", labels=THREEWAY_LABELS, name="summary", alpha=alpha)
    return pd.DataFrame(_rounded(rows), columns=LABEL_KEYS + ["summary", "k", "n", "share", "lo", "hi"])


def label_agreement_table(label_files):
    """Agreement of the trajectory labels with the choice labels on choice-labelled retrievals
    (:func:`ectlab.eval.labels.label_agreement`), pooled over models."""
    import pandas as pd

    from .labels import label_agreement
    df = pd.concat([pd.read_parquet(p) for p in label_files], ignore_index=True)
    if "choice_label" not in df or df.choice_label.isna().all():
        return label_agreement(df.iloc[:0].assign(choice_label=pd.Series(dtype=object)))
    return label_agreement(df)


# ----------------------------------------------------------------------------- stress probe
def stress_tasks(suite: str, tasks) -> list[str]:
    """The tasks of ``tasks`` that the swap-and-shift probe applies to: those whose goal names
    an object with another object of a different type in the scene to swap it with."""
    from ..tasks.suites import get_task
    out = []
    for t in tasks:
        spec = get_task(suite, t)
        named = [g[1] for g in spec.goals if g[0] in ("on", "in", "at")]
        if not named:
            continue
        o = next(x for x in spec.objects if x.name == named[0])
        if any(x.type != o.type for x in spec.objects if x.name != o.name):
            out.append(t)
    return out


def make_stress_suite(suite: str, tasks, n: int, seed: int, **kw):
    """Swap-and-shift probe episodes (:func:`ectlab.eval.stress.make_stress_episodes`) for the
    applicable tasks of one suite."""
    from .stress import make_stress_episodes
    eps = []
    for t in stress_tasks(suite, tasks):
        eps += make_stress_episodes(t, n, seed, suite=suite, **kw)
    return eps


def stress_table(record_files, episode_files):
    """Per model x suite: how the stress probe's rollouts choose (slot object = follows the
    source-bound slot, named object = follows the instruction, other, none), Wilson 95%."""
    import pandas as pd

    from ..stats import wilson
    from .stress import STRESS_CHOICES, stress_outcomes
    from .rollout import read_records
    eps = {}
    for p in episode_files:
        for e in load_episodes(p):
            eps.setdefault(e.suite, []).append(e)
    rows = []
    for p in record_files:
        rec = read_records(p)
        if not len(rec):
            continue
        suite = str(rec.suite.iloc[0])
        out = stress_outcomes(rec, eps[suite])
        info = {k: rec[k].iloc[0] for k in ("arch", "method", "scale", "seed")}
        for ch in STRESS_CHOICES:
            c = int((out.choice == ch).sum())
            pr, lo, hi = wilson(c, len(out))
            rows.append({**info, "suite": suite, "choice": ch, "k": c, "n": len(out), "share": round(pr, 4),
                         "lo": round(lo, 4), "hi": round(hi, 4)})
    return pd.DataFrame(rows, columns=["arch", "method", "scale", "seed", "suite", "choice", "k", "n", "share",
                                       "lo", "hi"])
