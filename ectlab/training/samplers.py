"""Batch samplers for the three training regimes (paper Sec. 5.1, App. F).

* ``standard``  -- :class:`IndependentSampler` over the original demos' timesteps.
* ``ect_data``  -- :class:`IndependentSampler` over originals + counterparts pooled.
* ``ect_loss``  -- :class:`PairSampler`: every batch holds B/2 matched pairs.

All samplers draw with replacement from their own seeded ``numpy`` PCG64 generator
(i.i.d. uniform draws; no epochs), so their complete state is the generator state
(``state_dict`` / ``load_state_dict``) and a resumed run continues the same stream.
"""
from __future__ import annotations

import os
from typing import Sequence

import numpy as np
import pandas as pd

from .dataset import DemoDataset

PAIR_COLUMNS = ("suite", "task", "instruction", "source_file", "source_demo",
                "counterpart_file", "counterpart_demo", "transform")


def early_weights(t: np.ndarray, early_steps: int, early_weight: float) -> np.ndarray | None:
    """Per-example sampling weights of the first-step focus: ``early_weight`` for timesteps
    ``t < early_steps`` of their demo, 1 otherwise; None when the focus is off."""
    if early_steps <= 0 or early_weight == 1.0:
        return None
    return np.where(np.asarray(t) < early_steps, float(early_weight), 1.0)


def _weighted_draw(rng: np.random.Generator, cum: np.ndarray, n: int) -> np.ndarray:
    """n i.i.d. indices with P(i) proportional to the increments of ``cum`` (cumulative weights)."""
    return np.searchsorted(cum, rng.random(n) * cum[-1], side="right")


class IndependentSampler:
    """I.i.d. draws of ``batch_size`` example rows from ``pool`` (rows of a dataset): uniform,
    or proportional to ``weights`` (aligned with ``pool``; e.g. :func:`early_weights`)."""

    def __init__(self, pool: Sequence[int] | np.ndarray, batch_size: int, seed: int,
                 weights: np.ndarray | None = None) -> None:
        self.pool = np.asarray(pool, dtype=np.int64)
        if self.pool.size == 0:
            raise ValueError("IndependentSampler: empty pool")
        self.batch_size = int(batch_size)
        self.rng = np.random.Generator(np.random.PCG64(seed))
        self._cum = None
        if weights is not None:
            w = np.asarray(weights, dtype=np.float64)
            if w.shape != self.pool.shape or (w < 0).any() or w.sum() <= 0:
                raise ValueError("IndependentSampler: weights must be non-negative, one per pool row, not all 0")
            self._cum = np.cumsum(w)

    def probabilities(self) -> np.ndarray:
        """(len(pool),) probability of each pool row per draw."""
        if self._cum is None:
            return np.full(self.pool.size, 1.0 / self.pool.size)
        return np.diff(self._cum, prepend=0.0) / self._cum[-1]

    def sample(self) -> np.ndarray:
        """(B,) example rows."""
        if self._cum is not None:
            return self.pool[_weighted_draw(self.rng, self._cum, self.batch_size)]
        return self.pool[self.rng.integers(0, self.pool.size, self.batch_size)]

    def state_dict(self) -> dict:
        return {"rng": self.rng.bit_generator.state}

    def load_state_dict(self, state: dict) -> None:
        self.rng.bit_generator.state = state["rng"]


def read_pair_index(path: str | os.PathLike) -> pd.DataFrame:
    """Read a pair-index CSV; file paths relative to the CSV's directory are kept as written
    (they are resolved against the working directory first, see :class:`PairSampler`)."""
    df = pd.read_csv(path, dtype=str, keep_default_na=False)
    missing = [c for c in ("source_file", "source_demo", "counterpart_file", "counterpart_demo") if c not in df]
    if missing:
        raise ValueError(f"{path}: pair index lacks columns {missing}")
    return df


def aligned_timestep(t_src: np.ndarray, len_src: np.ndarray, len_cp: np.ndarray) -> np.ndarray:
    """Counterpart timestep at the same normalised progress:
    ``t_cp = round(t_src / (T_src - 1) * (T_cp - 1))`` (round half up; T_src = 1 maps to 0)."""
    t_src = np.asarray(t_src, dtype=np.float64)
    den = np.maximum(np.asarray(len_src, dtype=np.float64) - 1.0, 1.0)
    prog = np.where(np.asarray(len_src) > 1, t_src / den, 0.0)
    return np.floor(prog * (np.asarray(len_cp, dtype=np.float64) - 1.0) + 0.5).astype(np.int64)


def _check_warp(row, r: int, len_src: int, len_cp: int) -> None:
    """Validate a pair row's optional time-warp columns against the loaded demo lengths."""
    warp = getattr(row, "time_warp", "")
    warp = "" if pd.isna(warp) else str(warp)
    if warp not in ("", "linear"):
        raise ValueError(f"pair row {r}: unknown time_warp {warp!r} (only 'linear')")
    for col, have in (("source_length", len_src), ("counterpart_length", len_cp)):
        want = getattr(row, col, "")
        if not pd.isna(want) and str(want) != "" and int(want) != int(have):
            demo, file = ((row.source_demo, row.source_file) if col == "source_length"
                          else (row.counterpart_demo, row.counterpart_file))
            raise ValueError(f"pair row {r}: {col} = {want} but {demo} of {file} has {int(have)} timesteps "
                             f"(stale pair index?)")


class PairSampler:
    """Matched (original, counterpart) pairs for the ECT loss.

    ``pair_index`` is a DataFrame or CSV path with (at least) ``source_file, source_demo,
    counterpart_file, counterpart_demo``; any such index works -- constructed
    counterparts or "natural" ones where both demos are originals.  Both demos of every
    row must be loaded in ``dataset`` (``missing="skip"`` drops rows that are not) and
    must carry the same instruction (else ``ValueError``).

    ``sample()`` returns (B,) rows: the first B/2 are sources, the last B/2 their
    counterparts, so rows i and i + B/2 form a pair.  A (pair, source timestep) is drawn
    uniformly over all source timesteps of all pairs (a pair is drawn with probability
    proportional to its source length, which makes the sources' marginal match
    independent sampling of the originals); the counterpart timestep follows by
    normalised progress (:func:`aligned_timestep`, a linear time warp: first frame to first
    frame, last to last).  Every index row is one element of
    the pair set E, so a source with k counterparts (e.g. mirror_x and mirror_y) is drawn
    k times as often as a source with one.  ``balanced=True`` is the balanced-pairs
    control: a source with k pairs has each of its rows weighted (1 + k) / k, so every
    original family (source + counterparts) gets its share under independent sampling of
    the pooled demos (ECT data), (1 + k) x its length.  ``early_steps`` / ``early_weight``:
    source timesteps t < early_steps are drawn early_weight times as often
    (:func:`early_weights`).

    Optional columns (written by :mod:`ectlab.training.natural_pairs`): ``source_length`` /
    ``counterpart_length`` must equal the loaded demos' lengths (else ``ValueError``: the
    index is stale), and ``time_warp`` must be empty or ``"linear"`` (the only warp).
    """

    def __init__(self, pair_index: pd.DataFrame | str | os.PathLike, dataset: DemoDataset, batch_size: int,
                 seed: int, missing: str = "error", balanced: bool = False, early_steps: int = 0,
                 early_weight: float = 1.0) -> None:
        if batch_size % 2:
            raise ValueError(f"PairSampler needs an even batch size, got {batch_size}")
        df = pair_index if isinstance(pair_index, pd.DataFrame) else read_pair_index(pair_index)
        src, cp, kept = [], [], []
        for r, row in enumerate(df.itertuples(index=False)):
            try:
                s = dataset.demo_index(row.source_file, row.source_demo)
                c = dataset.demo_index(row.counterpart_file, row.counterpart_demo)
            except KeyError:
                if missing == "skip":
                    continue
                raise
            if dataset.demos[s].instruction != dataset.demos[c].instruction:
                raise ValueError(f"pair row {r}: {row.source_demo} and {row.counterpart_demo} have different "
                                 f"instructions ({dataset.demos[s].instruction!r} vs "
                                 f"{dataset.demos[c].instruction!r})")
            _check_warp(row, r, dataset.demo_length[s], dataset.demo_length[c])
            src.append(s)
            cp.append(c)
            kept.append(r)
        if not src:
            raise ValueError("PairSampler: no usable pairs")
        self.dataset = dataset
        self.batch_size = int(batch_size)
        self.src_demo = np.asarray(src, dtype=np.int64)
        self.cp_demo = np.asarray(cp, dtype=np.int64)
        self.rows = np.asarray(kept, dtype=np.int64)
        self.src_len = dataset.demo_length[self.src_demo]
        self.cp_len = dataset.demo_length[self.cp_demo]
        self._cum = np.cumsum(self.src_len)
        self.rng = np.random.Generator(np.random.PCG64(seed))
        self.balanced = bool(balanced)
        self._wcum = None
        if self.balanced or early_weights(np.zeros(1), early_steps, early_weight) is not None:
            # a flat table over (pair, source timestep) with weight row_w x early weight
            inv = np.unique(self.src_demo, return_inverse=True)[1]
            k = np.bincount(inv)[inv].astype(np.float64)                   # pairs of each row's source
            row_w = (1.0 + k) / k if self.balanced else np.ones(self.num_pairs)
            self._flat_pair = np.repeat(np.arange(self.num_pairs), self.src_len)
            self._flat_t = np.arange(int(self._cum[-1])) - np.repeat(self._cum - self.src_len, self.src_len)
            ew = early_weights(self._flat_t, early_steps, early_weight)
            w = row_w[self._flat_pair] * (1.0 if ew is None else ew)
            self._wcum = np.cumsum(w)

    @property
    def num_pairs(self) -> int:
        return int(self.src_demo.size)

    def pair_probabilities(self) -> np.ndarray:
        """(num_pairs,) probability that a drawn pair is each index row."""
        if self._wcum is None:
            return self.src_len / self.src_len.sum()
        w = np.diff(self._wcum, prepend=0.0)
        return np.bincount(self._flat_pair, weights=w, minlength=self.num_pairs) / self._wcum[-1]

    def demos_used(self) -> np.ndarray:
        """Sorted unique demo indices that appear in some pair."""
        return np.unique(np.concatenate([self.src_demo, self.cp_demo]))

    def sample_pairs(self) -> tuple[np.ndarray, np.ndarray]:
        """(source rows (B/2,), counterpart rows (B/2,))."""
        n = self.batch_size // 2
        if self._wcum is not None:
            f = _weighted_draw(self.rng, self._wcum, n)
            p, t_src = self._flat_pair[f], self._flat_t[f]
        else:
            u = self.rng.integers(0, int(self._cum[-1]), n)
            p = np.searchsorted(self._cum, u, side="right")
            t_src = u - (self._cum[p] - self.src_len[p])
        t_cp = aligned_timestep(t_src, self.src_len[p], self.cp_len[p])
        ds = self.dataset
        return ds.demo_start[self.src_demo[p]] + t_src, ds.demo_start[self.cp_demo[p]] + t_cp

    def sample(self) -> np.ndarray:
        """(B,) rows = concat(sources, counterparts)."""
        s, c = self.sample_pairs()
        return np.concatenate([s, c])

    def state_dict(self) -> dict:
        return {"rng": self.rng.bit_generator.state}

    def load_state_dict(self, state: dict) -> None:
        self.rng.bit_generator.state = state["rng"]
