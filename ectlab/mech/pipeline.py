"""The mechanistic diagnostics as the workflow runs them: one job per diagnosis model and
analysis (readout, patching, injection), and the tables and figure over all models."""
from __future__ import annotations

import os
from pathlib import Path
from typing import Sequence

from ..io.atomic import atomic_path

MODEL_FIELDS = ("arch", "method", "scale", "seed")


def _load_policy(path: str):
    from ..eval.rollout import load_policy_checked
    from ..training.checkpoint import load_policy
    return load_policy_checked(path, lambda p: load_policy(p, use_ema=True))


def _write(df, out_path: str | os.PathLike) -> Path:
    out = Path(out_path)
    out.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(out) as tmp:
        df.to_parquet(tmp, engine="pyarrow", index=False)
    return out


def _episodes(files) -> dict:
    from ..eval.cells import load_episodes
    return {e.key: e for p in files for e in load_episodes(p)}


def _candidates(suite: str, tasks: Sequence[str]) -> list[tuple[str, str]]:
    from ..tasks.suites import get_task
    return [(t, get_task(suite, t).instruction) for t in tasks]


def load_queries(*, records_path: str, labels_path: str, episode_files, demo_files, trained_tasks,
                 min_queries: int, max_per_task: int | None):
    """(queries, {key: Episode}) of one diagnosis model (:func:`ectlab.mech.readout.select_queries`)."""
    import pandas as pd

    from ..eval.trajectories import DemoBank
    from ..eval.rollout import read_records
    from .readout import select_queries
    records = read_records(records_path)
    labels = pd.read_parquet(labels_path)
    episodes = _episodes(episode_files)
    bank = DemoBank.from_files(list(demo_files), max_per_task=max_per_task)
    return select_queries(records, labels, episodes, list(trained_tasks), bank, min_queries=min_queries), episodes


def readout_job(*, policy_path: str, records_path: str, labels_path: str, episode_files, demo_files,
                embeddings: str, out_path: str, suite: str, trained_tasks, min_queries: int,
                max_per_task: int | None, settle_steps: int, seed: int, model_info: dict) -> dict:
    """Readout rows (:func:`ectlab.mech.readout.readout_rows`) of one diagnosis model -> parquet;
    the mixed-scene pool is every stored episode of the given files."""
    import pandas as pd

    from ..language.embeddings import load_embeddings
    from .readout import ObservationCache, lang_lookup, readout_rows
    policy = _load_policy(policy_path)
    queries, episodes = load_queries(records_path=records_path, labels_path=labels_path,
                                     episode_files=episode_files, demo_files=demo_files,
                                     trained_tasks=trained_tasks, min_queries=min_queries,
                                     max_per_task=max_per_task)
    obs = ObservationCache(settle_steps)
    try:
        rows = readout_rows(policy, queries, _candidates(suite, trained_tasks),
                            lang_lookup(load_embeddings(embeddings)), list(episodes.values()), obs, seed,
                            model_info=model_info)
    finally:
        obs.close()
    _write(pd.DataFrame(rows), out_path)
    return {"queries": len(queries), "kinds": pd.Series([q.kind for q in queries]).value_counts().to_dict()}


def patching_job(*, policy_path: str, records_path: str, labels_path: str, episode_files, demo_files,
                 embeddings: str, out_path: str, suite: str, trained_tasks, min_queries: int,
                 max_per_task: int | None, settle_steps: int, seed: int, model_info: dict) -> dict:
    """Single-call patching rows (:func:`ectlab.mech.patching.patch_rows`) of one diagnosis model."""
    import pandas as pd

    from ..language.embeddings import load_embeddings
    from .patching import patch_rows
    from .readout import ObservationCache, lang_lookup
    policy = _load_policy(policy_path)
    queries, _ = load_queries(records_path=records_path, labels_path=labels_path, episode_files=episode_files,
                              demo_files=demo_files, trained_tasks=trained_tasks, min_queries=min_queries,
                              max_per_task=max_per_task)
    obs = ObservationCache(settle_steps)
    try:
        rows = patch_rows(policy, queries, _candidates(suite, trained_tasks), lang_lookup(load_embeddings(embeddings)),
                          obs, seed, settle_steps, model_info=model_info)
    finally:
        obs.close()
    _write(pd.DataFrame(rows), out_path)
    return {"queries": len(queries), "rows": len(rows)}


def injection_job(*, policy_path: str, episode_file: str, embeddings: str, records_out: str, out_path: str,
                  suite: str, tasks, n_rollouts: int, n_envs: int, n_exec: int, settle_steps: int,
                  horizon, terminate_on_success: bool, torch_threads: int, seed: int, model_info: dict) -> dict:
    """Persistent injection of one diagnosis model on every valid pair of ``tasks``
    (:func:`ectlab.mech.injection.enumerate_pairs`, enumerated before any rollout): the
    rollout records and the per-(pair, rollout, condition) outcomes -> parquet."""
    from ..eval.cells import load_episodes
    from ..eval.rollout import RolloutConfig, write_records
    from ..language.embeddings import load_embeddings
    from .injection import enumerate_pairs, pair_outcomes, run_injection
    pairs = enumerate_pairs(suite, list(tasks))
    if not pairs:
        raise ValueError(f"{suite}: no (source, target) pair of tasks {list(tasks)} has its target object "
                         "in the source scene")
    policy = _load_policy(policy_path)
    ids = {(e.task, e.episode): e for e in load_episodes(episode_file) if e.cell == "id"}
    cfg = RolloutConfig(horizon=horizon, n_exec=n_exec, settle_steps=settle_steps, n_envs=n_envs,
                        terminate_on_success=bool(terminate_on_success), torch_threads=torch_threads)
    records = run_injection(policy, pairs, ids, int(n_rollouts), cfg, load_embeddings(embeddings), seed,
                            model_info=model_info)
    write_records(records, records_out)
    out = pair_outcomes(records, pairs, suite)
    _write(out, out_path)
    return {"pairs": len(pairs), "rollouts": len(records)}


# ----------------------------------------------------------------------------- tables
def _concat(paths):
    import pandas as pd
    frames = [pd.read_parquet(p) for p in paths]
    frames = [f for f in frames if len(f)]
    return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()


def readout_table_from(paths, alpha: float = 0.05):
    from .readout import readout_table
    return readout_table(_concat(paths).to_dict("records"), alpha)


def readout_figure_from(paths, outputs: Sequence[str]) -> None:
    from .readout import readout_figure
    readout_figure(_concat(paths).to_dict("records"), outputs)


def patching_tables_from(paths, B: int, seed: int, alpha: float):
    """(L2-improvement table, target-specificity table) over every model's patching rows."""
    from .patching import patching_table, specificity_table
    rows = _concat(paths).to_dict("records")
    return patching_table(rows, B, seed, alpha), specificity_table(rows, B, seed, alpha)


def injection_table_from(paths):
    from .injection import injection_table
    return injection_table(_concat(paths))


def write_table(df, csv: str, md: str, tex: str | None = None, label: str | None = None) -> None:
    """CSV, Markdown (and LaTeX) of a table."""
    from ..report.table_writers import to_latex, to_markdown
    df.to_csv(csv, index=False)
    with open(md, "w", encoding="utf-8") as fh:
        fh.write(to_markdown(df, floatfmt=".4f"))
    if tex:
        with open(tex, "w", encoding="utf-8") as fh:
            fh.write(to_latex(df, floatfmt=".4f", label=label))
