"""What a training run learns from: the demos its mode needs and its batch sampler
(:func:`build_training_data`), read from ``cfg``'s original files, pair index or
counterpart files.  :func:`ectlab.training.train.train` calls it (or takes ``data``)."""
from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping

import numpy as np

from ..io.paths import resolve_pair_path
from ..seeding import derive_seed
from .config import PAIRED_MODES, TrainConfig
from .dataset import DemoDataset, path_key
from .samplers import IndependentSampler, PairSampler, early_weights, read_pair_index


@dataclass
class TrainingData:
    dataset: DemoDataset
    sampler: IndependentSampler | PairSampler
    n_original_demos: int
    n_counterpart_demos: int


def _demo_names(path: str) -> list[str]:
    from ..io import demo_names, open_demo_file
    with open_demo_file(path) as f:
        return demo_names(f)


def build_training_data(cfg: TrainConfig, embeddings: Mapping[str, np.ndarray] | None = None,
                        embed_fn=None) -> TrainingData:
    """Load the demos ``cfg.mode`` needs and build its sampler.

    * standard: the selected originals, independent sampling.
    * ect_data: originals + counterparts (those of ``pair_index`` whose source is a selected
      original, or every demo of ``counterpart_files`` if there is no index), pooled.
    * ect_loss: the same demos; pairs = index rows whose source is a selected original.
    * original_ect_loss: the selected originals only; pairs = rows of a natural pair index
      (:mod:`ectlab.training.natural_pairs`) whose source is a selected original, and whose
      partner must then be one too (else ``ValueError``: a held-out or unselected demo would
      be trained on); no counterpart demo is loaded.
    """
    orig_files = list(cfg.original_files)
    if not orig_files:
        raise ValueError("original_files is empty")
    orig_demos = list(cfg.original_demos) if cfg.original_demos is not None else [None] * len(orig_files)
    selected: set[tuple[str, str]] = set()
    base_by_name: dict[str, list[str]] = {}
    for p, names in zip(orig_files, orig_demos):
        for n in (_demo_names(p) if names is None else names):
            selected.add((path_key(p), n))
        base_by_name.setdefault(os.path.basename(p), []).append(path_key(p))

    def is_selected(file: str, name: str) -> bool:
        if (path_key(file), name) in selected:
            return True
        if os.path.exists(file):            # an existing file is matched by its real path only
            return False
        cands = base_by_name.get(os.path.basename(file), [])
        return len(cands) == 1 and (cands[0], name) in selected

    extra_files: list[str] = []
    extra_demos: list[list[str] | None] = []
    pairs = None
    if cfg.mode != "standard":
        if cfg.pair_index:
            df = read_pair_index(cfg.pair_index)
            base = Path(cfg.pair_index).parent
            df = df.assign(source_file=[resolve_pair_path(p, base) for p in df["source_file"]],
                           counterpart_file=[resolve_pair_path(p, base) for p in df["counterpart_file"]])
            keep = np.array([is_selected(f, n) for f, n in zip(df["source_file"], df["source_demo"])], dtype=bool)
            if cfg.pair_transforms is not None:
                if "transform" not in df:
                    raise ValueError(f"{cfg.pair_index}: pair_transforms needs a 'transform' column")
                keep &= df["transform"].isin(list(cfg.pair_transforms)).to_numpy()
            pairs = df[keep].reset_index(drop=True)
            if pairs.empty:
                hint = (" (the natural-pair rule found no same-instruction demos in different layouts?)"
                        if cfg.mode == "original_ect_loss" else "")
                raise ValueError(f"{cfg.pair_index}: no pair has its source among the selected originals{hint}")
            if cfg.mode == "original_ect_loss":
                for r, (f, n) in enumerate(zip(pairs["counterpart_file"], pairs["counterpart_demo"])):
                    if not is_selected(f, n):
                        raise ValueError(f"{cfg.pair_index}: original_ect_loss trains on the selected originals "
                                         f"only, but pair {pairs['source_demo'][r]} -> {n} ({f}) has a partner "
                                         f"outside them (a counterpart, held-out or other-subset demo; build "
                                         f"the natural index from the same selection)")
            else:
                by_file: dict[str, list[str]] = {}
                for f, n in zip(pairs["counterpart_file"], pairs["counterpart_demo"]):
                    by_file.setdefault(f, []).append(n)
                for f, names in by_file.items():
                    extra_files.append(f)
                    extra_demos.append(sorted(set(names)))
        else:
            extra_files = list(cfg.counterpart_files)
            extra_demos = [None] * len(extra_files)
    ds = DemoDataset(orig_files + extra_files, orig_demos + extra_demos, horizon=cfg.policy.horizon,
                     embeddings=embeddings, embed_fn=embed_fn)
    n_orig = sum(1 for d in ds.demos if is_selected(d.file, d.name))
    seed = derive_seed(cfg.seed, "sampler", cfg.mode)
    if cfg.mode in PAIRED_MODES:
        sampler = PairSampler(pairs, ds, cfg.batch_size, seed, balanced=cfg.pair_sampling == "balanced",
                              early_steps=cfg.early_steps, early_weight=cfg.early_weight)
    else:
        sampler = IndependentSampler(np.arange(len(ds)), cfg.batch_size, seed,
                                     weights=early_weights(ds.example_t.numpy(), cfg.early_steps, cfg.early_weight))
    return TrainingData(ds, sampler, n_orig, ds.num_demos - n_orig)
