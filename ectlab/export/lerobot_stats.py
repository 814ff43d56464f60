"""Statistics of the LeRobot export (``meta/stats.json`` and the per-episode
``stats/<feature>/<stat>`` columns), exact over all frames: vectors per dimension,
images per channel from pixel histograms, scaled to [0, 1]; quantiles are numpy's
linear ones."""
from __future__ import annotations

import math

import numpy as np

QUANTILES = (0.01, 0.10, 0.50, 0.90, 0.99)
QUANTILE_KEYS = tuple(f"q{round(q * 100):02d}" for q in QUANTILES)
STAT_KEYS = ("min", "max", "mean", "std", "count") + QUANTILE_KEYS


def vector_stats(x: np.ndarray) -> dict[str, np.ndarray]:
    """Statistics of ``x`` (N, D) or (N,) over its N frames: ``min, max, mean, std``
    (population) and the quantiles ``q01 .. q99``, each (D,) float64 (D = 1 for (N,)),
    and ``count`` (1,) int64 = N."""
    a = np.asarray(x, dtype=np.float64)
    a = a.reshape(len(a), -1)
    if len(a) == 0:
        raise ValueError("statistics of an empty array")
    out = {"min": a.min(0), "max": a.max(0), "mean": a.mean(0), "std": a.std(0),
           "count": np.array([len(a)], dtype=np.int64)}
    for key, v in zip(QUANTILE_KEYS, np.quantile(a, QUANTILES, axis=0)):
        out[key] = v
    return out


def channel_histograms(frames: np.ndarray) -> np.ndarray:
    """Per-channel pixel counts of ``frames`` (T, H, W, 3) uint8: (3, 256) int64."""
    return np.stack([np.bincount(frames[..., c].reshape(-1), minlength=256) for c in range(frames.shape[-1])]
                    ).astype(np.int64)


def histogram_quantile(counts: np.ndarray, q: float) -> float:
    """The ``q`` quantile of the values 0..255 with multiplicities ``counts`` (256,), as
    ``np.quantile(values, q)`` (linear interpolation) on the expanded values would give."""
    counts = np.asarray(counts, dtype=np.int64)
    cum = np.cumsum(counts)
    n = int(cum[-1])
    h = (n - 1) * float(q)
    lo = math.floor(h)
    hi = min(lo + 1, n - 1)
    v_lo = int(np.searchsorted(cum, lo, side="right"))
    v_hi = int(np.searchsorted(cum, hi, side="right"))
    return v_lo + (h - lo) * (v_hi - v_lo)


def image_stats(hist: np.ndarray, n_frames: int) -> dict[str, np.ndarray]:
    """LeRobot image statistics from per-channel histograms ``hist`` (3, 256) of
    ``n_frames`` frames: each statistic (3, 1, 1) float64 in [0, 1] (pixel / 255) over
    every pixel of the frames, ``count`` (1,) int64 = ``n_frames``."""
    hist = np.asarray(hist, dtype=np.int64)
    v = np.arange(hist.shape[1], dtype=np.float64)
    n = hist.sum(1).astype(np.float64)
    mean = (hist * v).sum(1) / n
    var = (hist * (v[None] - mean[:, None]) ** 2).sum(1) / n
    present = hist > 0
    out = {"min": np.array([v[r].min() for r in present]), "max": np.array([v[r].max() for r in present]),
           "mean": mean, "std": np.sqrt(var)}
    for key, q in zip(QUANTILE_KEYS, QUANTILES):
        out[key] = np.array([histogram_quantile(h, q) for h in hist])
    out = {k: (x / 255.0).reshape(-1, 1, 1) for k, x in out.items()}
    out["count"] = np.array([int(n_frames)], dtype=np.int64)
    return {k: out[k] for k in STAT_KEYS}


def stats_json(stats: dict[str, dict[str, np.ndarray]]) -> dict:
    return {k: {s: np.asarray(v).tolist() for s, v in st.items()} for k, st in stats.items()}
