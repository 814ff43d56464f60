"""The paper's tables, built from the evaluation records (paper Sec. 5, App. C, F.3, G, I).

Every builder is a pure function: a DataFrame of per-episode records (one row per
rollout, the columns of :data:`ectlab.eval.rollout.RECORD_FIELDS`) or of automatic labels
(:func:`ectlab.eval.labels.label_records`) in, a *tidy* numeric DataFrame out.  A matching
``*_display`` function turns the tidy frame into the paper-style table (percent strings,
intervals in brackets) that is written as Markdown and LaTeX; the CSV keeps the tidy
numbers (rates as fractions in [0, 1], rounded to :data:`DECIMALS` places).

Conventions (paper App. I):

* a model is ``(arch, method, scale)``; its success rate in a cell is the **mean over
  training seeds** of the per-seed rates, with the sample SD across seeds
  (:func:`ectlab.stats.seed_mean_sd`);
* a **Wilson** interval (:func:`ectlab.stats.wilson`) is computed on the rollouts pooled
  over seeds, a **Newcombe** interval (:func:`ectlab.stats.newcombe`) on the pooled
  difference of two models;
* the **hierarchical bootstrap** (:func:`ectlab.stats.hierarchical_bootstrap_diff`,
  seeds then rollouts) uses ``B`` replicates and a generator seeded with
  ``derive_seed(seed, <table>, <comparison>, arch, suite, cell)``, so every interval is
  reproducible and independent of which other rows the table has;
* nuisance vs counterfactual cells come from :mod:`ectlab.eval.cells`.

A grid that lacks some architecture, method or scale (e.g. the smoke configuration) gives
a table with fewer rows; a comparison whose reference is missing has empty (NaN) deltas.
Rows are in a fixed order (suite, arch, method, scale, cell as in :data:`SUITE_ORDER`,
:data:`ARCH_ORDER`, :data:`METHOD_ORDER`, scale descending, :data:`ectlab.eval.cells.CELLS`).
"""
from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Iterable, Mapping, Sequence

import numpy as np
import pandas as pd

from .eval.cells import CELL_INFO, CELLS, COUNTERFACTUAL_CELLS
from .eval.labels import COARSE_LABELS, label_share_rows
from .seeding import derive_seed
from .stats import fmt_ci, fmt_pct, hierarchical_bootstrap_diff, newcombe, seed_mean_sd, wilson
from .tables import to_latex, to_markdown

__all__ = [
    "five_cell", "counterfactual_main", "decomposition", "per_seed", "key_deltas", "sweep",
    "cross_arch", "label_shares", "source_completion", "swap_coverage", "swap_distances",
    "layout_distance", "read_records", "read_labels", "read_layouts", "write_table", "make_table",
    "make_swap_coverage", "TABLES", "DECIMALS", "model_keys",
]

SUITE_ORDER = ("spatial", "object", "goal", "long")
ARCH_ORDER = ("prefix", "cross", "replay")
METHOD_ORDER = ("standard", "ect_data", "ect_loss", "original_ect_loss", "replay")
LABEL_ORDER = tuple(COARSE_LABELS) + ("retrieval_like",)
SUITE_LABEL = {"spatial": "Spatial", "object": "Object", "goal": "Goal", "long": "Long"}
ARCH_LABEL = {"prefix": "prefix", "cross": "cross", "replay": "-"}
METHOD_LABEL = {"standard": "Standard", "ect_data": "ECT data", "ect_loss": "ECT data + ECT loss",
                "original_ect_loss": "Original data + ECT loss",     # natural pairs (paper Sec. 5.3)
                "replay": "Replay (nearest demo)"}   # the open-loop retriever reference (ectlab.eval.replay)
CELL_LABEL = {"id": "ID", "sem": "Sem.", "obj": "Obj.", "swap": "Swap", "task": "Task", "env": "Env."}
COARSE_LABEL_TEXT = {"correct": "Correct", "near_correct": "Near-correct", "source_retrieval": "Source retr.",
                     "other_task_retrieval": "Other-task retr.", "collapse": "Collapse",
                     "retrieval_like": "Retrieval-like"}
DECIMALS = 4              # rounding of every float in the CSV outputs
REFERENCE = "standard"    # the method ECT is compared against
REQUIRED = ("arch", "method", "scale", "seed", "suite", "task", "cell", "episode", "success")
EPISODE_KEYS = ("arch", "method", "scale", "seed", "suite", "task", "cell", "episode")


# ----------------------------------------------------------------------------- ordering
def _rank(col: str, value):
    order = {"suite": SUITE_ORDER, "arch": ARCH_ORDER, "method": METHOD_ORDER, "cell": CELLS,
             "label": LABEL_ORDER}.get(col)
    if order is not None:
        return (0, order.index(value), "") if value in order else (1, 0, str(value))
    return None


def sort_rows(df: pd.DataFrame, cols: Sequence[str], scale_descending: bool = True) -> pd.DataFrame:
    """Stable sort by ``cols`` in the paper's order (unknown values after known, by name)."""
    cols = [c for c in cols if c in df.columns]
    if not len(df) or not cols:
        return df.reset_index(drop=True)

    def key(s: pd.Series) -> pd.Series:
        if s.name == "scale":
            v = pd.to_numeric(s, errors="coerce")
            return -v if scale_descending else v
        if s.name in ("suite", "arch", "method", "cell", "label"):
            return s.map(lambda v: _rank(s.name, v))
        if s.name == "rule":
            return s.map(lambda v: (1, "") if v == "all" else (0, str(v)))
        if pd.api.types.is_numeric_dtype(s):
            return s
        return s.astype(str)

    return df.sort_values(list(cols), key=key, kind="mergesort").reset_index(drop=True)


def _present(values: Iterable, order: Sequence) -> list:
    vals = list(dict.fromkeys(values))
    return [v for v in order if v in vals] + sorted((v for v in vals if v not in order), key=str)


def _round(df: pd.DataFrame, decimals: int = DECIMALS) -> pd.DataFrame:
    out = df.copy()
    for c in out.columns:
        if pd.api.types.is_float_dtype(out[c]):
            out[c] = out[c].round(decimals)
    return out


def _empty(columns: Sequence[str]) -> pd.DataFrame:
    return pd.DataFrame({c: pd.Series(dtype=object) for c in columns})


# ----------------------------------------------------------------------------- inputs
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
        return _empty(list(columns or REQUIRED))
    return pd.concat(frames, ignore_index=True)


TABLE_COLUMNS = ("arch", "method", "scale", "seed", "suite", "task", "cell", "counterfactual", "episode",
                 "rule", "success", "source_success")
LABEL_COLUMNS = ("arch", "method", "scale", "seed", "suite", "task", "cell", "episode", "success",
                 "source_completion", "nn_task_euclid", "nn_task_dtw", "nn_is_source", "coarse_label")


def read_labels(paths: Sequence[str | os.PathLike]) -> pd.DataFrame:
    return read_records(paths, LABEL_COLUMNS)


# ----------------------------------------------------------------------------- building blocks
def _seed_counts(df: pd.DataFrame, keys: Sequence[str], value: str = "success") -> pd.DataFrame:
    g = df.groupby(list(keys) + ["seed"], sort=False, dropna=False)[value]
    out = g.agg(k="sum", n="size").reset_index()
    out["rate"] = out["k"] / out["n"]
    return out


def summarise(df: pd.DataFrame, keys: Sequence[str], value: str = "success", alpha: float = 0.05) -> pd.DataFrame:
    """Per ``keys``: seeds, pooled successes ``k`` and rollouts ``n``, the mean over seeds of
    the per-seed rates (``rate``), their SD (``sd``, NaN for one seed), the pooled rate and
    its Wilson interval (``lo``, ``hi``)."""
    keys = list(keys)
    cols = keys + ["n_seeds", "k", "n", "rate", "sd", "pooled", "lo", "hi"]
    if not len(df):
        return _empty(cols)
    per = _seed_counts(df, keys, value)
    rows = []
    for k, g in per.groupby(keys, sort=False, dropna=False):
        k = k if isinstance(k, tuple) else (k,)
        mean, sd = seed_mean_sd(g["rate"].to_numpy())
        kk, nn = int(g["k"].sum()), int(g["n"].sum())
        p, lo, hi = wilson(kk, nn, alpha)
        rows.append(dict(zip(keys, k), n_seeds=len(g), k=kk, n=nn, rate=mean, sd=sd, pooled=p, lo=lo, hi=hi))
    return pd.DataFrame(rows, columns=cols)


def model_keys(df: pd.DataFrame) -> list[tuple]:
    m = df[["arch", "method", "scale"]].drop_duplicates()
    return list(sort_rows(m, ["arch", "method", "scale"]).itertuples(index=False, name=None))


_models = model_keys        # the old private name


def _boot_seed(seed: int, *parts) -> int:
    return derive_seed(int(seed), *parts)


def _newcombe_or_nan(k1, n1, k2, n2, alpha):
    if not n1 or not n2:
        return (math.nan, math.nan, math.nan)
    return newcombe(int(k1), int(n1), int(k2), int(n2), alpha)


# ----------------------------------------------------------------------------- five-cell table
def five_cell(records: pd.DataFrame, alpha: float = 0.05) -> pd.DataFrame:
    """Success per suite x arch x method x scale x cell (paper Table app_pi05_unified_ect):
    the mean over seeds (``rate``), the seed SD and the Wilson interval of the pooled rollouts."""
    df = prepare_records(records)
    keys = ["suite", "arch", "method", "scale", "cell"]
    out = summarise(df, keys, alpha=alpha)
    out.insert(5, "counterfactual", out["cell"].map(lambda c: bool(CELL_INFO[c].counterfactual)
                                                    if c in CELL_INFO else False))
    return _round(sort_rows(out, keys))


def _rate_text(rate, lo=None, hi=None, sd=None) -> str:
    s = fmt_pct(rate)
    if s and sd is not None and not _missing(sd):
        s += f" ± {fmt_pct(sd)}"
    if s and lo is not None and not _missing(lo):
        s += f" {fmt_ci(lo, hi)}"
    return s


def _missing(x) -> bool:
    return x is None or (isinstance(x, (float, np.floating)) and not math.isfinite(float(x)))


def fmt_signed(x) -> str:
    """Percentage points with a sign: ``0.217 -> '+21.7'``, ``-0.003 -> '-0.3'``, 0 -> '0.0'."""
    s = fmt_pct(x)
    if not s or s == "0.0" or s.startswith("-"):
        return s
    return "+" + s


def fmt_signed_ci(lo, hi) -> str:
    if _missing(lo) or _missing(hi):
        return ""
    return f"[{fmt_signed(lo)}, {fmt_signed(hi)}]"


def _delta_text(d, lo, hi) -> str:
    s = fmt_signed(d)
    ci = fmt_signed_ci(lo, hi)
    return f"{s} {ci}" if s and ci else s


def _model_cols(df: pd.DataFrame) -> pd.DataFrame:
    out = pd.DataFrame(index=df.index)
    if "suite" in df:
        out["Suite"] = df["suite"].map(lambda s: SUITE_LABEL.get(s, s))
    if "arch" in df:
        out["Arch"] = df["arch"].map(lambda s: ARCH_LABEL.get(s, s))
    if "method" in df:
        out["Method"] = df["method"].map(lambda s: METHOD_LABEL.get(s, s))
    if "scale" in df:
        out["Data"] = df["scale"].map(lambda s: f"{int(s)}%")
    return out


def five_cell_display(tidy: pd.DataFrame) -> pd.DataFrame:
    keys = ["suite", "arch", "method", "scale"]
    cells = _present(tidy["cell"], CELLS) if len(tidy) else [c for c in CELLS]
    header = ["Suite", "Arch", "Method", "Data", "Seeds"] + [CELL_LABEL.get(c, c) for c in cells]
    rows = []
    for k, g in tidy.groupby(keys, sort=False):
        by = {r["cell"]: r for _, r in g.iterrows()}
        row = [SUITE_LABEL.get(k[0], k[0]), ARCH_LABEL.get(k[1], k[1]), METHOD_LABEL.get(k[2], k[2]),
               f"{int(k[3])}%", int(g["n_seeds"].max())]
        for c in cells:
            r = by.get(c)
            row.append("" if r is None else
                       _rate_text(r["rate"], r["lo"], r["hi"], r["sd"] if r["n_seeds"] > 1 else None))
        rows.append(row)
    out = pd.DataFrame(rows, columns=header)
    out["Seeds"] = out["Seeds"].astype("int64")
    return out


# ----------------------------------------------------------------------------- counterfactual main
def counterfactual_main(records: pd.DataFrame, main_scale: int = 100, alpha: float = 0.05,
                        cells: Sequence[str] = COUNTERFACTUAL_CELLS) -> pd.DataFrame:
    """Swap and Task success of every method at ``main_scale`` with the gain over Standard
    of the same architecture (paper Table counterfactual_main): ``gain`` = difference of the
    seed means, ``lo``/``hi`` = Newcombe interval of the pooled difference."""
    cols = ["suite", "arch", "method", "scale", "cell", "n_seeds", "k", "n", "rate", "sd", "ref_rate",
            "gain", "pooled_diff", "lo", "hi"]
    df = prepare_records(records)
    df = df[(df["scale"] == int(main_scale)) & df["cell"].isin(list(cells))]
    if not len(df):
        return _empty(cols)
    s = summarise(df, ["suite", "arch", "method", "scale", "cell"], alpha=alpha)
    ref = s[s["method"] == REFERENCE].set_index(["suite", "arch", "cell"])
    rows = []
    for _, r in s.iterrows():
        key = (r["suite"], r["arch"], r["cell"])
        row = {c: r[c] for c in ("suite", "arch", "method", "scale", "cell", "n_seeds", "k", "n", "rate", "sd")}
        row.update(ref_rate=math.nan, gain=math.nan, pooled_diff=math.nan, lo=math.nan, hi=math.nan)
        if key in ref.index:
            b = ref.loc[key]
            row["ref_rate"] = float(b["rate"])
            if r["method"] != REFERENCE:
                row["gain"] = float(r["rate"] - b["rate"])
                row["pooled_diff"], row["lo"], row["hi"] = _newcombe_or_nan(r["k"], r["n"], b["k"], b["n"], alpha)
        rows.append(row)
    out = pd.DataFrame(rows, columns=cols)
    return _round(sort_rows(out, ["suite", "arch", "method", "scale", "cell"]))


def counterfactual_main_display(tidy: pd.DataFrame) -> pd.DataFrame:
    cells = _present(tidy["cell"], CELLS) if len(tidy) else list(COUNTERFACTUAL_CELLS)
    keys = ["suite", "arch", "method", "scale"]
    if not len(tidy):
        return pd.DataFrame(columns=["Suite", "Arch", "Method", "Data"]
                            + [x for c in cells for x in (CELL_LABEL[c], f"Δ {CELL_LABEL[c]} [CI]")])
    index, rows = [], []
    for k, g in tidy.groupby(keys, sort=False):
        index.append(dict(zip(keys, k)))
        row = {}
        for c in cells:
            row[CELL_LABEL.get(c, c)] = ""
            row[f"Δ {CELL_LABEL.get(c, c)} [CI]"] = ""
        for _, r in g.iterrows():
            c = CELL_LABEL.get(r["cell"], r["cell"])
            row[c] = fmt_pct(r["rate"])
            row[f"Δ {c} [CI]"] = _delta_text(r["gain"], r["lo"], r["hi"])
        rows.append(row)
    return pd.concat([_model_cols(pd.DataFrame(index)), pd.DataFrame(rows)], axis=1)


# ----------------------------------------------------------------------------- decomposition
def _boot(a: pd.DataFrame, b: pd.DataFrame, B: int, seed: int, alpha: float) -> tuple[float, float, float]:
    if not len(a) or not len(b):
        return (math.nan, math.nan, math.nan)
    r = hierarchical_bootstrap_diff(a[["seed", "success"]], b[["seed", "success"]], B=int(B), seed=int(seed),
                                    alpha=alpha)
    return r["diff"], r["lo"], r["hi"]


def decomposition(records: pd.DataFrame, B: int = 1000, seed: int = 0, alpha: float = 0.05,
                  main_scale: int = 100) -> pd.DataFrame:
    """Delta-data = ECT data - Standard and Delta-loss = (ECT data + ECT loss) - ECT data per
    arch x suite x cell at ``main_scale`` (paper Table ect_decomposition), each with a
    hierarchical-bootstrap interval (seeds, then rollouts; ``B`` replicates).  A row needs at
    least one of the two deltas."""
    cols = ["arch", "suite", "cell", "counterfactual", "standard", "ect_data", "ect_loss", "delta_data",
            "delta_data_lo", "delta_data_hi", "delta_loss", "delta_loss_lo", "delta_loss_hi", "B"]
    df = prepare_records(records)
    df = df[(df["scale"] == int(main_scale)) & df["method"].isin(METHOD_ORDER)]
    rows = []
    for (arch, suite, cell), g in df.groupby(["arch", "suite", "cell"], sort=False):
        by = {m: g[g["method"] == m] for m in METHOD_ORDER}
        has = {m: len(v) > 0 for m, v in by.items()}
        if not ((has["standard"] and has["ect_data"]) or (has["ect_data"] and has["ect_loss"])):
            continue
        row = {"arch": arch, "suite": suite, "cell": cell,
               "counterfactual": bool(CELL_INFO[cell].counterfactual) if cell in CELL_INFO else False}
        for m in METHOD_ORDER:
            row[m] = (seed_mean_sd(_seed_counts(by[m], ["method"])["rate"].to_numpy())[0]
                      if has[m] else math.nan)
        row["delta_data"], row["delta_data_lo"], row["delta_data_hi"] = _boot(
            by["ect_data"], by["standard"], B, _boot_seed(seed, "decomposition", "data", arch, suite, cell), alpha)
        row["delta_loss"], row["delta_loss_lo"], row["delta_loss_hi"] = _boot(
            by["ect_loss"], by["ect_data"], B, _boot_seed(seed, "decomposition", "loss", arch, suite, cell), alpha)
        row["B"] = int(B)
        rows.append(row)
    out = pd.DataFrame(rows, columns=cols)
    return _round(sort_rows(out, ["arch", "suite", "cell"]))


def decomposition_display(tidy: pd.DataFrame) -> pd.DataFrame:
    out = pd.DataFrame({
        "Arch": tidy["arch"].map(lambda s: ARCH_LABEL.get(s, s)),
        "Suite": tidy["suite"].map(lambda s: SUITE_LABEL.get(s, s)),
        "Cell": tidy["cell"].map(lambda s: CELL_LABEL.get(s, s)),
        "Standard": tidy["standard"].map(fmt_pct),
        "ECT data": tidy["ect_data"].map(fmt_pct),
        "ECT data + ECT loss": tidy["ect_loss"].map(fmt_pct),
        "Δdata [CI]": [_delta_text(*v) for v in tidy[["delta_data", "delta_data_lo", "delta_data_hi"]]
                           .itertuples(index=False, name=None)],
        "Δloss [CI]": [_delta_text(*v) for v in tidy[["delta_loss", "delta_loss_lo", "delta_loss_hi"]]
                           .itertuples(index=False, name=None)],
    })
    return out.reset_index(drop=True)


# ----------------------------------------------------------------------------- per-seed values
def per_seed(records: pd.DataFrame, main_scale: int = 100) -> pd.DataFrame:
    """Per-seed success of every model at ``main_scale`` per suite x cell, with the mean and
    sample SD across seeds (paper Table pi05_expertonly_seed_values).  One ``seed_<s>``
    column per training seed in the grid (empty where a model lacks that seed)."""
    df = prepare_records(records)
    df = df[df["scale"] == int(main_scale)]
    keys = ["suite", "arch", "method", "scale", "cell"]
    seeds = sorted(int(s) for s in df["seed"].unique())
    cols = keys + [f"seed_{s}" for s in seeds] + ["n_seeds", "mean", "sd"]
    if not len(df):
        return _empty(cols)
    per = _seed_counts(df, keys)
    rows = []
    for k, g in per.groupby(keys, sort=False):
        row = dict(zip(keys, k)) | {f"seed_{s}": math.nan for s in seeds}
        for _, r in g.iterrows():
            row[f"seed_{int(r['seed'])}"] = float(r["rate"])
        row["n_seeds"] = len(g)
        row["mean"], row["sd"] = seed_mean_sd(g["rate"].to_numpy())
        rows.append(row)
    out = pd.DataFrame(rows, columns=cols)
    return _round(sort_rows(out, keys))


def per_seed_display(tidy: pd.DataFrame) -> pd.DataFrame:
    out = _model_cols(tidy)
    out["Cell"] = tidy["cell"].map(lambda s: CELL_LABEL.get(s, s))
    for c in tidy.columns:
        if c.startswith("seed_"):
            out[f"Seed {c[5:]}"] = tidy[c].map(fmt_pct)
    out["Mean"] = tidy["mean"].map(fmt_pct)
    out["Std."] = tidy["sd"].map(fmt_pct)
    return out.reset_index(drop=True)


# ----------------------------------------------------------------------------- key deltas
def key_deltas(records: pd.DataFrame, B: int = 1000, seed: int = 0, alpha: float = 0.05,
               main_scale: int = 100, cells: Sequence[str] = ("swap", "id")) -> pd.DataFrame:
    """ID and Swap deltas of every ECT method vs Standard of the same architecture at
    ``main_scale`` (paper Table key_delta_uncertainty): ``diff`` = difference of the seed
    means, with the Newcombe interval of the pooled difference and the hierarchical
    bootstrap interval (seeds, then rollouts)."""
    cols = ["arch", "suite", "method", "reference", "cell", "n_seeds", "ref_seeds", "diff", "pooled_diff",
            "newcombe_lo", "newcombe_hi", "boot_lo", "boot_hi", "B"]
    df = prepare_records(records)
    df = df[(df["scale"] == int(main_scale)) & df["cell"].isin(list(cells))]
    rows = []
    for (arch, suite, cell), g in df.groupby(["arch", "suite", "cell"], sort=False):
        ref = g[g["method"] == REFERENCE]
        if not len(ref):
            continue
        for method in _present(g["method"], METHOD_ORDER):
            if method == REFERENCE:
                continue
            a = g[g["method"] == method]
            d, blo, bhi = _boot(a, ref, B, _boot_seed(seed, "key_deltas", method, arch, suite, cell), alpha)
            pd_, nlo, nhi = _newcombe_or_nan(a["success"].sum(), len(a), ref["success"].sum(), len(ref), alpha)
            rows.append({"arch": arch, "suite": suite, "method": method, "reference": REFERENCE, "cell": cell,
                         "n_seeds": int(a["seed"].nunique()), "ref_seeds": int(ref["seed"].nunique()),
                         "diff": d, "pooled_diff": pd_, "newcombe_lo": nlo, "newcombe_hi": nhi,
                         "boot_lo": blo, "boot_hi": bhi, "B": int(B)})
    out = pd.DataFrame(rows, columns=cols)
    return _round(sort_rows(out, ["arch", "suite", "method", "cell"]))


def key_deltas_display(tidy: pd.DataFrame) -> pd.DataFrame:
    keys = ["arch", "suite", "method"]
    present = _present(tidy["cell"], CELLS) if len(tidy) else ["swap", "id"]
    cells = [c for c in ("swap", "id") if c in present] + [c for c in present if c not in ("swap", "id")]
    header = ["Arch", "Suite", "Comparison"]
    for c in cells:
        lab = CELL_LABEL.get(c, c)
        header += [f"Δ {lab}", f"{lab} Newcombe CI", f"{lab} bootstrap CI"]
    rows = []
    for k, g in tidy.groupby(keys, sort=False):
        row = [ARCH_LABEL.get(k[0], k[0]), SUITE_LABEL.get(k[1], k[1]),
               f"{METHOD_LABEL.get(k[2], k[2])} vs {METHOD_LABEL[REFERENCE]}"]
        by = {r["cell"]: r for _, r in g.iterrows()}
        for c in cells:
            r = by.get(c)
            row += (["", "", ""] if r is None else
                    [fmt_signed(r["diff"]), fmt_signed_ci(r["newcombe_lo"], r["newcombe_hi"]),
                     fmt_signed_ci(r["boot_lo"], r["boot_hi"])])
        rows.append(row)
    return pd.DataFrame(rows, columns=header)


# ----------------------------------------------------------------------------- data-scale sweep
def sweep(records: pd.DataFrame, alpha: float = 0.05, method: str = REFERENCE) -> pd.DataFrame:
    """Success of ``method`` (Standard) at every data scale in the grid, per arch x suite x
    cell (paper Table sweep): seed mean, pooled Wilson interval."""
    df = prepare_records(records)
    df = df[df["method"] == method]
    keys = ["arch", "method", "suite", "cell", "scale"]
    out = summarise(df, keys, alpha=alpha)
    return _round(sort_rows(out, keys, scale_descending=False))


def sweep_display(tidy: pd.DataFrame) -> pd.DataFrame:
    if not len(tidy):
        return pd.DataFrame(columns=["Arch", "Suite"])
    cells = _present(tidy["cell"], CELLS)
    scales = sorted(int(s) for s in tidy["scale"].unique())
    cols = [(c, s) for c in cells for s in scales]
    rows = []
    for (arch, suite), g in tidy.groupby(["arch", "suite"], sort=False):
        by = {(r["cell"], int(r["scale"])): r for _, r in g.iterrows()}
        row = {"Arch": ARCH_LABEL.get(arch, arch), "Suite": SUITE_LABEL.get(suite, suite)}
        for c, s in cols:
            r = by.get((c, s))
            row[f"{CELL_LABEL.get(c, c)} {s}%"] = "" if r is None else _rate_text(r["rate"], r["lo"], r["hi"])
        rows.append(row)
    return pd.DataFrame(rows)


# ----------------------------------------------------------------------------- cross-architecture
def cross_arch(records: pd.DataFrame, main_scale: int = 100, alpha: float = 0.05,
               archs: tuple[str, str] = ("prefix", "cross")) -> pd.DataFrame:
    """Prefix vs cross architecture per method x suite x cell at ``main_scale`` (only methods
    trained with both): seed means, ``diff`` = first - second, Newcombe interval of the
    pooled difference."""
    a1, a2 = archs
    cols = ["suite", "method", "scale", "cell", f"{a1}", f"{a1}_n", f"{a2}", f"{a2}_n", "diff", "pooled_diff",
            "lo", "hi"]
    df = prepare_records(records)
    df = df[(df["scale"] == int(main_scale)) & df["arch"].isin([a1, a2])]
    if not len(df):
        return _empty(cols)
    s = summarise(df, ["suite", "arch", "method", "scale", "cell"], alpha=alpha).set_index(
        ["suite", "method", "scale", "cell", "arch"])
    rows = []
    for (suite, method, scale, cell), _ in df.groupby(["suite", "method", "scale", "cell"], sort=False):
        k1, k2 = (suite, method, scale, cell, a1), (suite, method, scale, cell, a2)
        if k1 not in s.index or k2 not in s.index:
            continue
        r1, r2 = s.loc[k1], s.loc[k2]
        pdiff, lo, hi = _newcombe_or_nan(r1["k"], r1["n"], r2["k"], r2["n"], alpha)
        rows.append({"suite": suite, "method": method, "scale": int(scale), "cell": cell,
                     a1: float(r1["rate"]), f"{a1}_n": int(r1["n"]), a2: float(r2["rate"]),
                     f"{a2}_n": int(r2["n"]), "diff": float(r1["rate"] - r2["rate"]), "pooled_diff": pdiff,
                     "lo": lo, "hi": hi})
    out = pd.DataFrame(rows, columns=cols)
    return _round(sort_rows(out, ["suite", "method", "scale", "cell"]))


def cross_arch_display(tidy: pd.DataFrame) -> pd.DataFrame:
    a1, a2 = tidy.columns[4], tidy.columns[6]
    out = _model_cols(tidy[["suite", "method", "scale"]])
    out["Cell"] = tidy["cell"].map(lambda s: CELL_LABEL.get(s, s))
    out[ARCH_LABEL.get(a1, a1)] = tidy[a1].map(fmt_pct)
    out[ARCH_LABEL.get(a2, a2)] = tidy[a2].map(fmt_pct)
    out[f"Δ ({a1} - {a2}) [CI]"] = [_delta_text(*v) for v in tidy[["diff", "lo", "hi"]]
                                        .itertuples(index=False, name=None)]
    return out.reset_index(drop=True)


# ----------------------------------------------------------------------------- behaviour labels
def label_shares(labels: pd.DataFrame, alpha: float = 0.05) -> pd.DataFrame:
    """Share of each automatic coarse label per suite x arch x method x scale x cell, pooled
    over seeds and episodes, with Wilson intervals (paper Fig. human_rollout_labels,
    Tables threeway_human / human_label_uncertainty, here with automatic labels).  The four
    coarse labels partition every group; ``retrieval_like`` (``aggregate`` True) is
    source + other-task retrieval."""
    cols = ["suite", "arch", "method", "scale", "cell", "label", "aggregate", "k", "n", "share", "lo", "hi"]
    if labels is None or not len(labels):
        return _empty(cols)
    df = prepare_records(labels, ("arch", "method", "scale", "seed", "suite", "cell", "coarse_label"))
    keys = ["suite", "arch", "method", "scale", "cell"]
    rows = label_share_rows(df, keys, combined={"retrieval_like": ("source_retrieval", "other_task_retrieval")},
                            alpha=alpha)
    out = pd.DataFrame([{**r, "aggregate": r["label"] == "retrieval_like"} for r in rows], columns=cols)
    return _round(sort_rows(out, keys + ["label"]))


def label_shares_display(tidy: pd.DataFrame) -> pd.DataFrame:
    keys = ["suite", "arch", "method", "scale", "cell"]
    header = ["Suite", "Arch", "Method", "Data", "Cell", "N"] + [COARSE_LABEL_TEXT[lab] for lab in LABEL_ORDER]
    rows = []
    for k, g in tidy.groupby(keys, sort=False):
        by = {r["label"]: r for _, r in g.iterrows()}
        row = [SUITE_LABEL.get(k[0], k[0]), ARCH_LABEL.get(k[1], k[1]), METHOD_LABEL.get(k[2], k[2]),
               f"{int(k[3])}%", CELL_LABEL.get(k[4], k[4]), int(g["n"].iloc[0])]
        for lab in LABEL_ORDER:
            r = by.get(lab)
            row.append("" if r is None else f"{int(r['k'])}/{int(r['n'])} ({_rate_text(r['share'], r['lo'], r['hi'])})")
        rows.append(row)
    out = pd.DataFrame(rows, columns=header)
    out["N"] = out["N"].astype("int64")
    return out


def source_completion(records: pd.DataFrame, labels: pd.DataFrame | None = None, alpha: float = 0.05,
                      cells: Sequence[str] = COUNTERFACTUAL_CELLS) -> pd.DataFrame:
    """Source completion (the *source* task's predicates hold at the terminal state) and NN
    source (the nearest training demonstration belongs to the source task, automatic labels,
    ``nn_is_source``) of the counterfactual cells, per suite x model x cell x rule plus a
    ``rule == "all"`` row (paper Table app_probe_retrieval_after_ect), Wilson intervals on
    rollouts pooled over seeds.  Without ``labels`` the NN columns are empty."""
    cols = ["suite", "arch", "method", "scale", "cell", "rule", "n", "source_k", "source_rate", "source_lo",
            "source_hi", "nn_n", "nn_source_k", "nn_source_rate", "nn_lo", "nn_hi"]
    df = prepare_records(records, REQUIRED + ("source_success",))
    df = df[df["cell"].isin(list(cells))].copy()
    df["rule"] = df["rule"].map(lambda r: "none" if r is None or (isinstance(r, float) and r != r) else str(r)) \
        if "rule" in df.columns else "none"
    if labels is not None and len(labels) and len(df):
        lab = prepare_records(labels, EPISODE_KEYS + ("nn_is_source",))[list(EPISODE_KEYS) + ["nn_is_source"]]
        lab = lab.drop_duplicates(list(EPISODE_KEYS))
        df = df.merge(lab, on=list(EPISODE_KEYS), how="left", validate="many_to_one")
    else:
        df["nn_is_source"] = np.nan
    rows = []
    keys = ["suite", "arch", "method", "scale", "cell"]

    def row(k, rule, g):
        n = len(g)
        sk = int(g["source_success"].sum())
        _, slo, shi = wilson(sk, n, alpha)
        nn = g["nn_is_source"].dropna().astype(bool)
        out = dict(zip(keys, k), rule=rule, n=n, source_k=sk, source_rate=sk / n, source_lo=slo, source_hi=shi,
                   nn_n=len(nn), nn_source_k=math.nan, nn_source_rate=math.nan, nn_lo=math.nan, nn_hi=math.nan)
        if len(nn):
            nk = int(nn.sum())
            _, nlo, nhi = wilson(nk, len(nn), alpha)
            out.update(nn_source_k=nk, nn_source_rate=nk / len(nn), nn_lo=nlo, nn_hi=nhi)
        return out

    for k, g in df.groupby(keys, sort=False):
        for rule, gr in g.groupby("rule", sort=True):
            rows.append(row(k, rule, gr))
        rows.append(row(k, "all", g))
    out = pd.DataFrame(rows, columns=cols)
    if len(out):
        out["nn_source_k"] = out["nn_source_k"].astype("Int64")
    return _round(sort_rows(out, keys + ["rule"]))


def source_completion_display(tidy: pd.DataFrame) -> pd.DataFrame:
    out = _model_cols(tidy[["suite", "arch", "method", "scale"]])
    out["Cell"] = tidy["cell"].map(lambda s: CELL_LABEL.get(s, s))
    out["Rule"] = tidy["rule"]
    out["N"] = tidy["n"].astype("int64")
    out["Source completion"] = [_rate_text(*v) for v in tidy[["source_rate", "source_lo", "source_hi"]]
                                .itertuples(index=False, name=None)]
    out["NN source"] = [_rate_text(*v) for v in tidy[["nn_source_rate", "nn_lo", "nn_hi"]]
                        .itertuples(index=False, name=None)]
    return out.reset_index(drop=True)


# ----------------------------------------------------------------------------- swap coverage
def layout_distance(a: Mapping[str, Sequence[float]], b: Mapping[str, Sequence[float]]) -> float:
    """Mean planar (x, y) distance in metres over the objects and fixtures two layouts share
    (``{name: [x, y, ...]}``); NaN when they share none."""
    names = sorted(set(a) & set(b))
    if not names:
        return math.nan
    pa = np.array([[float(a[n][0]), float(a[n][1])] for n in names])
    pb = np.array([[float(b[n][0]), float(b[n][1])] for n in names])
    return float(np.mean(np.linalg.norm(pa - pb, axis=1)))


def _nearest(layout, bank: list) -> float:
    d = [layout_distance(layout, b) for b in bank]
    d = [x for x in d if not math.isnan(x)]
    return min(d) if d else math.nan


def swap_distances(swap: pd.DataFrame, originals: pd.DataFrame, transformed: pd.DataFrame,
                   ident: pd.DataFrame | None = None) -> pd.DataFrame:
    """Per evaluation episode: the layout distance (m) to the nearest original training
    layout and to the nearest transformed (ECT counterpart) training layout of the same
    suite and task.  Every input has columns suite, task, layout (``{name: [x, y, yaw]}``);
    ``swap`` and ``ident`` (the ID episodes, the reference scale) also ``episode``.
    Returns suite, task, cell (swap / id), episode, to_original, to_transformed."""
    banks_o = {k: list(g["layout"]) for k, g in originals.groupby(["suite", "task"], sort=False)}
    banks_t = ({k: list(g["layout"]) for k, g in transformed.groupby(["suite", "task"], sort=False)}
               if len(transformed) else {})
    rows = []
    for cell, frame in (("swap", swap), ("id", ident)):
        if frame is None:
            continue
        for r in frame.itertuples(index=False):
            key = (r.suite, r.task)
            rows.append({"suite": r.suite, "task": r.task, "cell": cell, "episode": int(r.episode),
                         "to_original": _nearest(r.layout, banks_o.get(key, [])),
                         "to_transformed": _nearest(r.layout, banks_t.get(key, []))})
    out = pd.DataFrame(rows, columns=["suite", "task", "cell", "episode", "to_original", "to_transformed"])
    return sort_rows(out, ["suite", "task", "cell", "episode"])


def swap_coverage(distances: pd.DataFrame, id_quantile: float = 90.0) -> pd.DataFrame:
    """Per suite (paper Table swap_coverage; distances in cm): the ID scale (the
    ``id_quantile``-th percentile of ID-to-original distances), the median distance of the
    Swap states to the original and to the transformed layouts, the minimum distance to the
    transformed layouts, and the fraction of Swap states within the ID scale of each set."""
    cols = ["suite", "n_swap", "n_tasks", "id_scale_cm", "median_to_original_cm", "median_to_transformed_cm",
            "min_to_original_cm", "min_to_transformed_cm", "within_id_scale_original",
            "within_id_scale_transformed"]
    rows = []
    for suite in _present(distances["suite"], SUITE_ORDER) if len(distances) else []:
        d = distances[distances["suite"] == suite]
        sw, idd = d[d["cell"] == "swap"], d[d["cell"] == "id"]
        if not len(sw):
            continue
        ido = idd["to_original"].dropna()
        scale = float(np.percentile(ido, id_quantile)) if len(ido) else math.nan
        o, t = sw["to_original"].dropna(), sw["to_transformed"].dropna()

        def within(x):
            return float((x <= scale).mean()) if len(x) and not math.isnan(scale) else math.nan

        def cm(x, f):
            return 100.0 * float(f(x)) if len(x) else math.nan

        rows.append({"suite": suite, "n_swap": len(sw), "n_tasks": int(sw["task"].nunique()),
                     "id_scale_cm": 100.0 * scale if not math.isnan(scale) else math.nan,
                     "median_to_original_cm": cm(o, np.median), "median_to_transformed_cm": cm(t, np.median),
                     "min_to_original_cm": cm(o, np.min), "min_to_transformed_cm": cm(t, np.min),
                     "within_id_scale_original": within(o), "within_id_scale_transformed": within(t)})
    return _round(pd.DataFrame(rows, columns=cols))


def swap_coverage_display(tidy: pd.DataFrame) -> pd.DataFrame:
    def cm(x):
        return "" if _missing(x) else f"{float(x):.1f}"
    return pd.DataFrame({
        "Suite": tidy["suite"].map(lambda s: SUITE_LABEL.get(s, s)),
        "N Swap": tidy["n_swap"].astype("int64"),
        "ID scale (cm)": tidy["id_scale_cm"].map(cm),
        "Median to original (cm)": tidy["median_to_original_cm"].map(cm),
        "Median to transformed (cm)": tidy["median_to_transformed_cm"].map(cm),
        "Min to transformed (cm)": tidy["min_to_transformed_cm"].map(cm),
        "Within ID scale of original (%)": tidy["within_id_scale_original"].map(fmt_pct),
        "Within ID scale of transformed (%)": tidy["within_id_scale_transformed"].map(fmt_pct),
    })


def _norm(p) -> str:
    return os.path.normpath(os.fspath(p))


def read_layouts(*, episode_files: Sequence = (), demo_files: Sequence = (), counterpart_files: Sequence = (),
                 subsets: Mapping | str | None = None, scale: int = 100, pair_index: str | None = None) -> dict:
    """Layouts from the stored files: ``{"episodes", "originals", "transformed"}`` frames
    with suite, task, (cell, episode,) layout.

    * episodes: the ``scene`` of every stored evaluation episode;
    * originals: the ``layout`` of every demo in the ``scale``% training pool of
      ``subsets`` (``results/subsets/subsets.json``; all demos without it);
    * transformed: the ``layout`` of every counterpart whose source demo is in that pool
      (and, with ``pair_index``, that the pair index lists).
    """
    from .io import as_str as _attr
    from .io import demo_layout, episode_names, iter_demos, open_counterpart_file, open_demo_file, open_episode_file
    from .io import scene_layout as _scene_layout
    if isinstance(subsets, (str, os.PathLike)):
        with open(subsets) as fh:
            subsets = json.load(fh)
    pool = None
    if subsets is not None:
        chosen = subsets.get(str(int(scale)), {})
        pool = {_norm(k): set(v) for k, v in chosen.items()}
        pool |= {os.path.basename(k): v for k, v in list(pool.items())}
    listed = None
    if pair_index is not None:
        pi = pd.read_csv(pair_index)
        listed = {(os.path.basename(str(f)), str(d)) for f, d in zip(pi["counterpart_file"], pi["counterpart_demo"])}
    eps, orig, trans = [], [], []
    for p in sorted({_norm(p) for p in episode_files}):
        with open_episode_file(p) as f:
            for name in episode_names(f):
                g = f["episodes"][name]
                eps.append({"suite": _attr(g.attrs["suite"]), "task": _attr(g.attrs["task"]),
                            "cell": _attr(g.attrs["cell"]), "episode": int(g.attrs["episode"]),
                            "layout": _scene_layout(_attr(g.attrs["scene"]))})
    for p in sorted({_norm(p) for p in demo_files}):
        keep = None if pool is None else pool.get(p, pool.get(os.path.basename(p)))
        with open_demo_file(p) as f:
            suite, task = _attr(f.attrs["suite"]), _attr(f.attrs["task"])
            for name, g in iter_demos(f):
                if keep is not None and name not in keep:
                    continue
                orig.append({"suite": suite, "task": task, "demo": name, "layout": demo_layout(g)})
    for p in sorted({_norm(p) for p in counterpart_files}):
        with open_counterpart_file(p) as f:
            suite, task = _attr(f.attrs["suite"]), _attr(f.attrs["task"])
            src_file = _attr(f.attrs["source_file"])
            keep = None if pool is None else pool.get(src_file)
            for name, g in iter_demos(f):
                if keep is not None and _attr(g.attrs["source_demo"]) not in keep:
                    continue
                if listed is not None and (os.path.basename(p), name) not in listed:
                    continue
                trans.append({"suite": suite, "task": task, "demo": name, "layout": demo_layout(g)})
    cols = ["suite", "task", "layout"]
    return {"episodes": pd.DataFrame(eps, columns=["suite", "task", "cell", "episode", "layout"]),
            "originals": pd.DataFrame(orig, columns=cols[:2] + ["demo", "layout"]),
            "transformed": pd.DataFrame(trans, columns=cols[:2] + ["demo", "layout"])}


# ----------------------------------------------------------------------------- writing
def write_table(tidy: pd.DataFrame, display: pd.DataFrame, csv: str, md: str, tex: str,
                caption: str | None = None, label: str | None = None) -> None:
    """CSV of the tidy numbers; Markdown and booktabs LaTeX of the display table."""
    for p in (csv, md, tex):
        Path(p).parent.mkdir(parents=True, exist_ok=True)
    _round(tidy).to_csv(csv, index=False, lineterminator="\n")
    with open(md, "w", encoding="utf-8", newline="\n") as fh:
        fh.write(to_markdown(display, floatfmt=".1f"))
    with open(tex, "w", encoding="utf-8", newline="\n") as fh:
        fh.write(to_latex(display, floatfmt=".1f", caption=caption, label=label))


def _tables() -> dict:
    from .report.registry import paper_tables, resolve
    return {a.name: (resolve(a.builder), resolve(a.display), tuple(x for x in a.inputs if x != "replay"),
                     a.latex_caption) for a in paper_tables()}


#: name -> (builder, display, needs, caption): a view of :mod:`ectlab.report.registry`
TABLES = _tables()


def make_table(name: str, *, outputs: Mapping[str, str], records: Sequence = (), labels: Sequence = (),
               **params) -> pd.DataFrame:
    """Read the inputs of table ``name`` (:data:`TABLES`), build it and write
    ``outputs["csv"]``, ``outputs["md"]``, ``outputs["tex"]``.  ``params``: ``B``,
    ``seed``, ``alpha``, ``main_scale`` (each table takes the ones it uses)."""
    if name not in TABLES:
        raise ValueError(f"unknown table {name!r}; known: {sorted(TABLES)}")
    builder, display, needs, caption = TABLES[name]
    args = []
    if "records" in needs:
        args.append(read_records(records, TABLE_COLUMNS))
    if "labels" in needs:
        args.append(read_labels(labels) if labels else None)
    from .report.registry import artifact
    kw = {k: params[k] for k in artifact(name).params if k in params and params[k] is not None}
    tidy = builder(*args, **kw)
    level = f"{100 * (1 - float(params.get('alpha') or 0.05)):g}%"
    write_table(tidy, display(tidy), outputs["csv"], outputs["md"], outputs["tex"],
                caption=caption.format(level=level), label=f"tab:{name}")
    return tidy


def make_swap_coverage(*, outputs: Mapping[str, str], episode_files: Sequence, demo_files: Sequence,
                       counterpart_files: Sequence = (), subsets: str | None = None, pair_index: str | None = None,
                       scale: int = 100, id_quantile: float = 90.0, distances_csv: str | None = None) -> pd.DataFrame:
    """Read the layouts (:func:`read_layouts`), write the swap-coverage table (and, with
    ``distances_csv``, the per-episode distances)."""
    lay = read_layouts(episode_files=episode_files, demo_files=demo_files, counterpart_files=counterpart_files,
                       subsets=subsets, scale=scale, pair_index=pair_index)
    eps = lay["episodes"]
    d = swap_distances(eps[eps["cell"] == "swap"], lay["originals"], lay["transformed"], eps[eps["cell"] == "id"])
    if distances_csv:
        _round(d).to_csv(distances_csv, index=False, lineterminator="\n")
    tidy = swap_coverage(d, id_quantile=id_quantile)
    write_table(tidy, swap_coverage_display(tidy), outputs["csv"], outputs["md"], outputs["tex"],
                caption=("Layout distances (cm) from Swap states to the nearest original and transformed (ECT) "
                         f"training layout of the same task; ID scale = {id_quantile:g}th percentile of "
                         "ID-to-original distances."),
                label="tab:swap_coverage")
    return tidy
