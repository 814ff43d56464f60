"""Visual separability of the counterpart constructions (paper App. F, design principle iii).

A construction is useful when the scene reveals which action is required: under one
instruction, the first agent-view frame of a counterpart must tell its branch apart from
the original's (the paper's front-back Object mirror fails this and ID fell from 94% to
24%).  Here, per task, a ridge classifier on the t = 0 agent-view pixels (downsampled to
``SIZE`` x ``SIZE``, standardised) predicts the branch (``original`` or the transform) of
every demo of the family pool, with ``FOLDS``-fold cross-validation over source demos (a
source and all its counterparts are in the same fold, so the classifier never sees the
test scene's own mirror image).  Per (suite, transform) the table reports the recall of
that branch pooled over tasks (Wilson interval) and the pixel-distance ratio
``between / within``: the mean distance from a counterpart's frame to its source's, over
the mean distance between two sources' frames (under 1: the construction moves the scene
less than the layout noise does).  Only the training data are read.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np
import pandas as pd

SIZE = 16            # frames are block-averaged to SIZE x SIZE x 3
FOLDS = 5
RIDGE = 10.0


def frame_features(frames: np.ndarray, size: int = SIZE) -> np.ndarray:
    """(n, H, W, 3) uint8 -> (n, s * s * 3) float64 in [0, 1] by block averaging, s =
    min(size, H, W); the bottom / right edge rows that do not fill a block are dropped."""
    n, h, w, c = frames.shape
    size = min(size, h, w)
    frames = frames[:, : h - h % size, : w - w % size]
    h, w = frames.shape[1:3]
    x = frames.reshape(n, size, h // size, size, w // size, c).mean((2, 4)) / 255.0
    return x.reshape(n, -1).astype(np.float64)


def cv_predict(x: np.ndarray, y: Sequence[str], groups: Sequence[int], folds: int = FOLDS,
               lam: float = RIDGE) -> np.ndarray:
    """Cross-validated predictions of a one-vs-rest ridge classifier (closed form, dual):
    fold of a sample = ``groups`` mod ``folds``; returns the predicted labels (n,)."""
    y = np.asarray(y)
    classes = np.unique(y)
    g = np.asarray(groups) % folds
    pred = np.empty(len(y), dtype=y.dtype)
    for f in np.unique(g):
        tr, te = g != f, g == f
        if len(np.unique(y[tr])) < 2:
            pred[te] = y[tr][0] if tr.any() else classes[0]
            continue
        mu, sd = x[tr].mean(0), x[tr].std(0) + 1e-6
        xs, xt = (x[tr] - mu) / sd, (x[te] - mu) / sd
        onehot = (y[tr][:, None] == classes[None, :]).astype(np.float64) * 2 - 1
        alpha = np.linalg.solve(xs @ xs.T + lam * np.eye(len(xs)), onehot)
        pred[te] = classes[np.argmax((xt @ xs.T) @ alpha, axis=1)]
    return pred


def first_frame(file: str, demo: str) -> np.ndarray:
    from ..io import open_demo_file
    with open_demo_file(file) as f:
        return np.asarray(f["data"][demo]["obs"]["agentview_rgb"][0])


def separability_rows(pairs: pd.DataFrame, read=first_frame, alpha: float = 0.05) -> pd.DataFrame:
    """One row per (suite, transform) from a pair index (columns suite, task, source_file,
    source_demo, counterpart_file, counterpart_demo, transform); ``read(file, demo)`` gives
    a demo's t = 0 agent-view frame."""
    from ..stats import wilson
    hits: dict[tuple[str, str], list[bool]] = {}
    ratio: dict[tuple[str, str], list[float]] = {}
    for (suite, task), g in pairs.groupby(["suite", "task"], sort=True):
        src = sorted(set(zip(g["source_file"], g["source_demo"])))
        sid = {s: i for i, s in enumerate(src)}
        frames, labels, groups = [], [], []
        for s in src:
            frames.append(read(*s))
            labels.append("original")
            groups.append(sid[s])
        for r in g.itertuples(index=False):
            frames.append(read(r.counterpart_file, r.counterpart_demo))
            labels.append(str(r.transform))
            groups.append(sid[(r.source_file, r.source_demo)])
        x = frame_features(np.stack(frames))
        pred = cv_predict(x, labels, groups)
        lab = np.asarray(labels)
        xs = x[: len(src)]
        within = np.mean([np.linalg.norm(xs[i] - xs[j]) for i in range(len(src)) for j in range(i + 1, len(src))]) \
            if len(src) > 1 else np.nan
        for tr in sorted(set(labels)):
            m = lab == tr
            hits.setdefault((suite, tr), []).extend((pred[m] == tr).tolist())
            if tr != "original":
                d = [np.linalg.norm(x[len(src) + k] - xs[groups[len(src) + k]])
                     for k in range(len(labels) - len(src)) if labels[len(src) + k] == tr]
                ratio.setdefault((suite, tr), []).append(float(np.mean(d) / within))
    rows = []
    for (suite, tr), h in sorted(hits.items()):
        k, n = int(np.sum(h)), len(h)
        _, lo, hi = wilson(k, n, alpha)
        rows.append({"suite": suite, "branch": tr, "n": n, "recalled": k, "recall": round(k / n, 3),
                     "ci_low": round(lo, 3), "ci_high": round(hi, 3),
                     "between_within": (round(float(np.mean(ratio[(suite, tr)])), 2)
                                        if (suite, tr) in ratio else None)})
    return pd.DataFrame(rows)


def separability_table(pair_index: str, alpha: float = 0.05) -> pd.DataFrame:
    """:func:`separability_rows` of a pair-index CSV (paths as written, or relative to it)."""
    from pathlib import Path
    from ..training.samplers import read_pair_index
    from ..io.paths import resolve_pair_path
    df = read_pair_index(pair_index)
    base = Path(pair_index).parent
    df = df.assign(source_file=[resolve_pair_path(p, base) for p in df["source_file"]],
                   counterpart_file=[resolve_pair_path(p, base) for p in df["counterpart_file"]])
    return separability_rows(df, alpha=alpha)
