"""The layout study as the workflow runs it: selections -> pair indices -> training
configurations -> trained models (see :mod:`ectlab.layout_study.budgets`); the evaluation
side (rollouts to records, the oracle) is :mod:`ectlab.layout_study.evaluation`, kept apart
so that no evaluation module enters the training rules' code digest
(:mod:`ectlab.run.code_digest`).

All models of the study use the same number of updates and batch size (compute-matched);
the rest of the recipe (learning rate, warm-up, EMA, action horizon, the shared
``training.recipe``) is the main grid's.
"""
from __future__ import annotations

import os
import shutil
from pathlib import Path
from typing import Sequence

from ..io.atomic import atomic_path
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
    with atomic_path(out_csv) as tmp:
        df.to_csv(tmp, index=False)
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
    from ..training.checkpoint import load_checkpoint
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
    deliver (:func:`ectlab.language.embeddings.save_embeddings`)."""
    from ..io import delivered_texts
    from ..language.embeddings import save_embeddings
    from .family import OBJECTS, instruction
    texts = sorted(set(delivered_texts(episode_files)) | {instruction(o) for o in OBJECTS})
    save_embeddings(out_path, texts)
    return texts
