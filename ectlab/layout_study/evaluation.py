"""The evaluation side of the layout study as the workflow runs it: rollouts of a trained
model on its cells' stored episodes (records) and the oracle on every stored episode.

Kept out of :mod:`ectlab.layout_study.pipeline` (training) because these entry points import
:mod:`ectlab.eval.pipeline`, and every module a training script can import enters its code
digest (:mod:`ectlab.run.code_digest`): an edit to the evaluation code must not retrain models.
"""
from __future__ import annotations

import os
from typing import Sequence


def evaluate_layout_model(*, policy_path: str, episode_files: Sequence[str], embeddings: str, out_path: str,
                          model: str, seed: int, n_envs: int, n_exec: int, settle_steps: int, horizon: int,
                          terminate_on_success: bool, torch_threads: int, eval_seed: int) -> dict:
    """Roll out one layout-study model on its cells' stored episodes (records as
    :func:`ectlab.eval.pipeline.evaluate_model`; ``method`` = the model name)."""
    from ..eval.pipeline import evaluate_model
    return evaluate_model(policy_path=policy_path, episode_files=list(episode_files), embeddings=embeddings,
                          out_path=out_path, model_info={"arch": "prefix", "method": model, "scale": 100,
                                                         "seed": int(seed)},
                          n_envs=n_envs, n_exec=n_exec, settle_steps=settle_steps, horizon={"layout": int(horizon)},
                          terminate_on_success=terminate_on_success, torch_threads=torch_threads, seed=eval_seed)


def oracle_summary(episode_files: Sequence[str], out_csv: str, min_rate: float):
    """The oracle (:func:`ectlab.eval.oracle.run_oracle`, scripted expert from each episode's
    initial state) on every stored episode; per-cell counts to ``out_csv``; raises
    :class:`ectlab.eval.pipeline.BrokenCellError` for a cell below ``min_rate``."""
    import pandas as pd

    from ..eval.pipeline import BrokenCellError, oracle_rows
    from ..stats import wilson
    from .cells import LAYOUT_CELLS
    df = pd.DataFrame(oracle_rows(list(episode_files)))
    rows = []
    for cell in [c for c in LAYOUT_CELLS if c in set(df.cell)]:
        g = df[df.cell == cell]
        k, n = int(g.success.sum()), len(g)
        p, lo, hi = wilson(k, n)
        rows.append({"cell": cell, "n": n, "successes": k, "rate": round(p, 4), "lo": round(lo, 4),
                     "hi": round(hi, 4)})
    out = pd.DataFrame(rows, columns=["cell", "n", "successes", "rate", "lo", "hi"])
    os.makedirs(os.path.dirname(os.path.abspath(out_csv)), exist_ok=True)
    out.to_csv(out_csv, index=False)
    bad = out[out.rate < min_rate]
    if len(bad):
        raise BrokenCellError("layout-study oracle success below {:.0%} in: {}".format(
            min_rate, ", ".join(f"{r.cell} {r.successes}/{r.n}" for r in bad.itertuples())))
    return out
