"""The training stage as the workflow runs it: one grid job (arch, method, scale, seed).

Training runs in a work directory that survives an interrupted job (so a rerun resumes
from its last checkpoint bit-exactly, see :func:`ectlab.training.train.train`); the
declared outputs are copied from it when training has finished.
"""
from __future__ import annotations

import json
import shutil
from pathlib import Path

from ..policy.config import PolicyConfig
from .config import TrainConfig
from .train import train

#: Grid methods trained on the object-centric counterparts, and the training mode of each.
OBJECT_METHODS = {"ect_obj_data": "ect_data", "ect_obj_loss": "ect_loss"}


def grid_train_config(*, arch: str, method: str, scale: int, seed: int, demo_files, subsets: str,
                      embeddings: str, pair_index: str | None, image_size: int, steps: int, batch_size: int,
                      lr: float, warmup_steps: int, ema_decay: float, horizon: int, checkpoint_every: int,
                      device: str, threads: int, recipe: dict | None = None,
                      validate_every: int = 0, natural_pairs: str | None = None,
                      object_pairs: str | None = None) -> TrainConfig:
    """The TrainConfig of one grid job.

    ``pair_index``: the constructed pair index (ECT data / ECT loss pairs, and the held-out
    validation families of every method).  ``natural_pairs``: the natural pair index
    (:func:`ectlab.training.natural_pairs.write_natural_pairs` of this job's scale), the
    pairs of ``method = "original_ect_loss"`` (required there, unused otherwise).
    ``object_pairs``: the object-centric pair index (:mod:`ectlab.data.object_centric`), the
    counterparts of ``method = "ect_obj_data"`` / ``"ect_obj_loss"`` (trained as the modes
    ``ect_data`` / ``ect_loss`` on those counterparts instead of the mirrors; required there).
    Validation always reads ``pair_index`` (the mirror families), so every method is
    validated on the same held-out pairs.

    ``recipe``: the shared training recipe, ``{"policy": {PolicyConfig field: value},
    "train": {TrainConfig field: value}}`` (config key ``training.recipe``), applied on top
    of the grid's settings; held-out demos (subsets.json ``heldout``) become the job's
    validation split.
    """
    with open(subsets) as fh:
        sub = json.load(fh)
    if str(scale) not in sub:
        raise ValueError(f"{subsets} has no subset for scale {scale}% (has {sorted(sub)})")
    chosen = sub[str(scale)]
    files = [str(p) for p in demo_files]
    missing = [p for p in files if p not in chosen]
    if missing:
        raise ValueError(f"{subsets} does not list demo file(s) {missing}")
    recipe = dict(recipe or {})
    unknown = set(recipe) - {"policy", "train"}
    if unknown:
        raise ValueError(f"training recipe: unknown sections {sorted(unknown)} (expected 'policy', 'train')")
    pol = PolicyConfig.from_dict({"arch": arch, "image_size": int(image_size), "horizon": int(horizon),
                                  **dict(recipe.get("policy") or {})})
    if method == "original_ect_loss" and not natural_pairs:
        raise ValueError("method original_ect_loss needs a natural pair index (natural_pairs)")
    mode = OBJECT_METHODS.get(method, method)
    if method in OBJECT_METHODS and not object_pairs:
        raise ValueError(f"method {method} needs the object-centric pair index (object_pairs)")
    train_pairs = {"standard": None, "original_ect_loss": natural_pairs,
                   **{m: object_pairs for m in OBJECT_METHODS}}.get(method, pair_index)
    held = sub.get("heldout", {})
    heldout = tuple(tuple(held.get(p, [])) for p in files) if any(held.get(p) for p in files) else None
    cfg = TrainConfig(
        policy=pol, heldout_demos=heldout, validate_every=int(validate_every),
        validation_pairs=pair_index if heldout else None,
        mode=mode, original_files=tuple(files), original_demos=tuple(tuple(chosen[p]) for p in files),
        pair_index=train_pairs, embeddings=embeddings,
        steps=int(steps), batch_size=int(batch_size), lr=float(lr), warmup_steps=int(warmup_steps),
        ema_decay=float(ema_decay), seed=int(seed), threads=int(threads), device=device,
        checkpoint_every=int(checkpoint_every),
    )
    extra = dict(recipe.get("train") or {})
    return cfg.replace(**extra) if extra else cfg


def train_grid_job(*, work_dir: str, outputs: dict, **kw) -> dict:
    """Train (or resume) into ``work_dir``; copy policy.pt, log.csv, config.json,
    versions.json and validation.json to the declared ``outputs`` (keys policy, log_csv,
    config, versions, validation; a missing key is not copied)."""
    cfg = grid_train_config(**kw)
    summary = train(cfg, work_dir, resume_finished=False)
    src = Path(work_dir)
    for key, name in (("policy", "policy.pt"), ("log_csv", "log.csv"), ("config", "config.json"),
                      ("versions", "versions.json"), ("validation", "validation.json")):
        if key not in outputs:
            continue
        Path(outputs[key]).parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(src / name, outputs[key])
    return {k: v for k, v in summary.items() if k != "instructions"}
