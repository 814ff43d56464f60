"""The layout study as the workflow runs it: selections -> pair indices -> training
configurations -> trained models -> records (see :mod:`ectlab.layout_study.budgets`).

All models of the study use the same number of updates and batch size (compute-matched);
the rest of the recipe (learning rate, warm-up, EMA, action horizon, the shared
``training.recipe``) is the main grid's.
"""
from __future__ import annotations

import os
import shutil
from pathlib import Path
from typing import Sequence

from ..policy.config import PolicyConfig
from ..training.config import TrainConfig
from .budgets import MODELS, read_selection


def write_layout_natural_pairs(selections_json: str, selection: str, out_csv: str, *, seed: int,
                               min_displacement: float, partners_per_demo: int = 1):
    """The natural pair index (:func:`ectlab.training.natural_pairs.build_natural_pairs`)
    among one selection's demos, written to ``out_csv``."""
    from ..training.natural_pairs import build_natural_pairs
    sel = read_selection(selections_json, selection)
    files = list(sel)
    df = build_natural_pairs(files, [sel[f] for f in files], seed=seed, min_displacement=min_displacement,
                             partners_per_demo=partners_per_demo)
    if df.empty:
        raise ValueError(f"{selections_json}/{selection}: no natural pairs (same instruction, different layout)")
    os.makedirs(os.path.dirname(os.path.abspath(out_csv)), exist_ok=True)
    tmp = f"{out_csv}.partial"
    df.to_csv(tmp, index=False)
    os.replace(tmp, out_csv)
    return df


def layout_train_config(*, model: str, seed: int, selections: str, embeddings: str, pairs: str | None,
                        image_size: int, steps: int, batch_size: int, lr: float, warmup_steps: int,
                        ema_decay: float, horizon: int, checkpoint_every: int, device: str, threads: int,
                        recipe: dict | None = None) -> TrainConfig:
    """The TrainConfig of one layout-study model (``pairs``: the natural or constructed pair
    index the model's :class:`~ectlab.layout_study.budgets.ModelSpec` asks for, else None)."""
    if model not in MODELS:
        raise KeyError(f"unknown layout-study model {model!r}; known: {list(MODELS)}")
    spec = MODELS[model]
    if (spec.pairs is None) != (pairs is None):
        raise ValueError(f"model {model}: pairs {'required' if spec.pairs else 'not used'} "
                         f"({spec.pairs or 'none'}), got {pairs!r}")
    sel = read_selection(selections, spec.selection)
    files = list(sel)
    recipe = dict(recipe or {})
    unknown = set(recipe) - {"policy", "train"}
    if unknown:
        raise ValueError(f"training recipe: unknown sections {sorted(unknown)} (expected 'policy', 'train')")
    pol = PolicyConfig.from_dict({"arch": "prefix", "image_size": int(image_size), "horizon": int(horizon),
                                  **dict(recipe.get("policy") or {})})
    cfg = TrainConfig(policy=pol, mode=spec.mode, original_files=tuple(files),
                      original_demos=tuple(tuple(sel[f]) for f in files), pair_index=pairs,
                      embeddings=embeddings, steps=int(steps), batch_size=int(batch_size), lr=float(lr),
                      warmup_steps=int(warmup_steps), ema_decay=float(ema_decay), seed=int(seed),
                      threads=int(threads), device=device, checkpoint_every=int(checkpoint_every))
    extra = dict(recipe.get("train") or {})
    return cfg.replace(**extra) if extra else cfg


def train_layout_model(*, work_dir: str, outputs: dict, **kw) -> dict:
    """Train (or resume) one model into ``work_dir``; copy policy.pt, log.csv and config.json
    to the declared ``outputs`` (keys policy, log_csv, config)."""
    from ..training.train import train
    cfg = layout_train_config(**kw)
    summary = train(cfg, work_dir, resume_finished=False)
    for key, name in (("policy", "policy.pt"), ("log_csv", "log.csv"), ("config", "config.json")):
        if key in outputs:
            Path(outputs[key]).parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(Path(work_dir) / name, outputs[key])
    return {k: v for k, v in summary.items() if k != "instructions"}


def pool_summary(policy_path: str | os.PathLike) -> dict:
    """Training pool of a checkpoint: original / counterpart demos, examples (timesteps),
    updates, batch size and epochs over the pool (``updates * batch_size / examples``, the
    paper's CALVIN budget measure)."""
    from ..training.train import load_checkpoint
    ck = load_checkpoint(policy_path)
    ex, cfg = ck.get("extra") or {}, ck["config"]
    n = int(ex.get("n_examples", 0))
    if n < 1:
        raise ValueError(f"{policy_path}: checkpoint records no training examples")
    steps, bs = int(cfg["steps"]), int(cfg["batch_size"])
    return {"n_original_demos": int(ex.get("n_original_demos", 0)),
            "n_counterpart_demos": int(ex.get("n_counterpart_demos", 0)),
            "n_examples": n, "n_pairs": ex.get("n_pairs"), "updates": steps, "batch_size": bs,
            "epochs": round(steps * bs / n, 4)}


def layout_embeddings(episode_files: Sequence[str], out_path: str) -> list[str]:
    """Embed every training instruction of the family and every text the stored episodes
    deliver (:func:`ectlab.language.save_embeddings`)."""
    from ..io import delivered_texts
    from ..language import save_embeddings
    from .family import OBJECTS, instruction
    texts = sorted(set(delivered_texts(episode_files)) | {instruction(o) for o in OBJECTS})
    save_embeddings(out_path, texts)
    return texts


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
