"""The inputs of the paper tables and figures: evaluation records (one row per rollout, the
columns of :data:`ectlab.eval.rollout.RECORD_FIELDS`) and automatic labels
(:func:`ectlab.eval.labels.label_records`), read from parquet (:func:`read_records`,
:func:`read_labels`) and validated (:func:`prepare_records`); the models a frame holds
(:func:`model_keys`)."""
from __future__ import annotations

import os
from typing import Sequence

import numpy as np
import pandas as pd

from .formatting import empty_frame, sort_rows

REQUIRED = ("arch", "method", "scale", "seed", "suite", "task", "cell", "episode", "success")
EPISODE_KEYS = ("arch", "method", "scale", "seed", "suite", "task", "cell", "episode")


def prepare_records(records: pd.DataFrame, required: Sequence[str] = REQUIRED) -> pd.DataFrame:
    """Validate and normalise a records frame: ``success`` as 0/1 ints, ``scale`` and
    ``seed`` as ints.  Raises ValueError naming missing columns."""
    if not isinstance(records, pd.DataFrame):
        raise ValueError(f"records must be a pandas DataFrame, got {type(records).__name__}")
    missing = [c for c in required if c not in records.columns]
    if missing:
        raise ValueError(f"records lack column(s) {missing} (have {list(records.columns)})")
    df = records.copy()
    for c in ("success", "source_success"):
        if c in df.columns:
            try:
                v = df[c].astype("float64")
            except (TypeError, ValueError):
                raise ValueError(f"column {c!r} must be 0/1 (or bool) in every row") from None
            if v.isna().any() or not v.isin((0.0, 1.0)).all():
                raise ValueError(f"column {c!r} must be 0/1 (or bool) in every row")
            df[c] = v.astype(np.int64)
    for c in ("scale", "seed", "episode"):
        if c in df.columns:
            df[c] = pd.to_numeric(df[c]).astype(np.int64)
    for c in ("arch", "method", "suite", "task", "cell"):
        if c in df.columns:
            df[c] = df[c].astype(str)
    return df


def read_records(paths: Sequence[str | os.PathLike], columns: Sequence[str] | None = None) -> pd.DataFrame:
    """Concatenate evaluation-record parquet files (``columns``: only those that exist)."""
    import pyarrow.parquet as pq
    frames = []
    for p in sorted({os.fspath(p) for p in paths}):
        cols = None
        if columns is not None:
            have = set(pq.read_schema(p).names)
            cols = [c for c in columns if c in have]
        frames.append(pd.read_parquet(p, engine="pyarrow", columns=cols))
    if not frames:
        return empty_frame(list(columns or REQUIRED))
    return pd.concat(frames, ignore_index=True)


TABLE_COLUMNS = ("arch", "method", "scale", "seed", "suite", "task", "cell", "counterfactual", "episode",
                 "rule", "success", "source_success")
LABEL_COLUMNS = ("arch", "method", "scale", "seed", "suite", "task", "cell", "episode", "success",
                 "source_completion", "nn_task_euclid", "nn_task_dtw", "nn_is_source", "coarse_label")


def read_labels(paths: Sequence[str | os.PathLike]) -> pd.DataFrame:
    """Concatenate label parquet files (the :data:`LABEL_COLUMNS` they have)."""
    return read_records(paths, LABEL_COLUMNS)


def model_keys(df: pd.DataFrame) -> list[tuple]:
    """The distinct (arch, method, scale) of ``df`` in the paper's order."""
    m = df[["arch", "method", "scale"]].drop_duplicates()
    return list(sort_rows(m, ["arch", "method", "scale"]).itertuples(index=False, name=None))
