"""The paper's tables, built from the evaluation records (paper Sec. 5, App. C, F.3, G, I).

Every builder is a pure function: a DataFrame of per-episode records (one row per
rollout, the columns of :data:`ectlab.eval.rollout.RECORD_FIELDS`) or of automatic labels
(:func:`ectlab.eval.labels.label_records`) in (read and validated by
:mod:`ectlab.report.records`), a *tidy* numeric DataFrame out.  A matching ``*_display``
function turns the tidy frame into the paper-style table (percent strings, intervals in
brackets) that is written as Markdown and LaTeX; the CSV keeps the tidy numbers (rates as
fractions in [0, 1], rounded to :data:`ectlab.report.formatting.DECIMALS` places).
:func:`make_table` reads a table's inputs and parameters from :mod:`ectlab.report.registry`
and writes it; the swap-coverage table is :mod:`ectlab.report.swap_coverage`.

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
Rows are in a fixed order (suite, arch, method, scale, cell as in
:data:`~ectlab.report.formatting.SUITE_ORDER`, :data:`~ectlab.report.formatting.ARCH_ORDER`,
:data:`~ectlab.report.formatting.METHOD_ORDER`, scale descending,
:data:`ectlab.eval.cells.CELLS`; :func:`ectlab.report.formatting.sort_rows`).
"""
from __future__ import annotations

import math
from typing import Mapping, Sequence

import numpy as np
import pandas as pd

from ..eval.cells import CELL_INFO, CELLS, COUNTERFACTUAL_CELLS
from ..eval.labels import label_share_rows
from ..seeding import derive_seed
from ..stats import fmt_pct, hierarchical_bootstrap_diff, mcnemar_exact, newcombe, seed_mean_sd, wilson
from .formatting import (ARCH_LABEL, CELL_LABEL, COARSE_LABEL_TEXT, LABEL_ORDER, METHOD_LABEL, METHOD_ORDER,
                         SUITE_LABEL, delta_text, empty_frame, fmt_signed, fmt_signed_ci, in_order, is_missing,
                         model_columns, rate_text, round_floats, sort_rows, write_table)
from .records import EPISODE_KEYS, REQUIRED, TABLE_COLUMNS, prepare_records, read_labels, read_records

__all__ = [
    "five_cell", "counterfactual_main", "counterfactual_per_task", "decomposition", "per_seed", "key_deltas",
    "sweep", "cross_arch", "label_shares", "source_completion", "five_cell_display", "counterfactual_main_display",
    "counterfactual_per_task_display", "decomposition_display", "per_seed_display", "key_deltas_display",
    "sweep_display", "cross_arch_display", "label_shares_display", "source_completion_display", "summarise",
    "make_table", "TABLES", "REFERENCE",
]

REFERENCE = "standard"    # the method ECT is compared against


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
        return empty_frame(cols)
    per = _seed_counts(df, keys, value)
    rows = []
    for k, g in per.groupby(keys, sort=False, dropna=False):
        k = k if isinstance(k, tuple) else (k,)
        mean, sd = seed_mean_sd(g["rate"].to_numpy())
        kk, nn = int(g["k"].sum()), int(g["n"].sum())
        p, lo, hi = wilson(kk, nn, alpha)
        rows.append(dict(zip(keys, k), n_seeds=len(g), k=kk, n=nn, rate=mean, sd=sd, pooled=p, lo=lo, hi=hi))
    return pd.DataFrame(rows, columns=cols)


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
    return round_floats(sort_rows(out, keys))


def five_cell_display(tidy: pd.DataFrame) -> pd.DataFrame:
    keys = ["suite", "arch", "method", "scale"]
    cells = in_order(tidy["cell"], CELLS) if len(tidy) else [c for c in CELLS]
    header = ["Suite", "Arch", "Method", "Data", "Seeds"] + [CELL_LABEL.get(c, c) for c in cells]
    rows = []
    for k, g in tidy.groupby(keys, sort=False):
        by = {r["cell"]: r for _, r in g.iterrows()}
        row = [SUITE_LABEL.get(k[0], k[0]), ARCH_LABEL.get(k[1], k[1]), METHOD_LABEL.get(k[2], k[2]),
               f"{int(k[3])}%", int(g["n_seeds"].max())]
        for c in cells:
            r = by.get(c)
            row.append("" if r is None else
                       rate_text(r["rate"], r["lo"], r["hi"], r["sd"] if r["n_seeds"] > 1 else None))
        rows.append(row)
    out = pd.DataFrame(rows, columns=header)
    out["Seeds"] = out["Seeds"].astype("int64")
    return out


# ----------------------------------------------------------------------------- counterfactual main
#: the columns of :func:`counterfactual_main` after its model keys (``counterfactual_per_task``
#: has the same, with ``task`` after ``suite``)
_CF_VALUES = ["n_seeds", "k", "n", "rate", "sd", "per_seed", "ref_rate", "ref_per_seed", "gain", "boot_lo",
              "boot_hi", "B", "pooled_diff", "lo", "hi", "pairing", "n_pairs", "method_only", "ref_only",
              "mcnemar_p"]
_PAIR_KEYS = ["seed", "task", "episode"]


def _per_seed_text(g: pd.DataFrame) -> str:
    """The per-seed successes of one model in one group, ``"k/n"`` per training seed in
    seed order (e.g. ``"1/20, 3/20, 6/20"``): what the mean over seeds averages."""
    c = g.groupby("seed", sort=True)["success"].agg(["sum", "size"])
    return ", ".join(f"{int(k)}/{int(n)}" for k, n in zip(c["sum"], c["size"]))


def _paired_episodes(a: pd.DataFrame, ref: pd.DataFrame) -> dict:
    """The paired test of ``a`` vs ``ref`` on the stored episodes both rolled out.

    Every model replays the same stored episodes (suite, task, cell, episode index), so a
    rollout of ``a`` and one of ``ref`` on the same episode *by models trained with the same
    seed index* form a pair (``pairing = "seed+episode"``); a seed only one model has gives
    no pairs.  Pooling seeds on an episode instead would turn each pair into a rate and leave
    no binary outcome to test, so with no shared seed there is no test (``pairing =
    "none"``, NaN).  ``method_only`` / ``ref_only``: the discordant pairs, ``mcnemar_p``
    their exact two-sided McNemar p-value (:func:`ectlab.stats.mcnemar_exact`).  The pairs
    of one episode under different seeds are treated as independent units, which they are
    not (the same scene); the seed-level bootstrap, not this p-value, is the interval."""
    shared = sorted(set(a["seed"]) & set(ref["seed"]))
    none = {"pairing": "none", "n_pairs": 0, "method_only": math.nan, "ref_only": math.nan,
            "mcnemar_p": math.nan}
    if not shared:
        return none
    x = a[a["seed"].isin(shared)][_PAIR_KEYS + ["success"]]
    y = ref[ref["seed"].isin(shared)][_PAIR_KEYS + ["success"]]
    m = x.merge(y, on=_PAIR_KEYS, suffixes=("_a", "_b"), validate="one_to_one")
    if not len(m):
        return none
    sa, sb = m["success_a"].astype(bool), m["success_b"].astype(bool)
    b, c = int((sa & ~sb).sum()), int((~sa & sb).sum())
    return {"pairing": "seed+episode", "n_pairs": len(m), "method_only": b, "ref_only": c,
            "mcnemar_p": mcnemar_exact(b, c)}


def _counterfactual_rows(records: pd.DataFrame, keys: Sequence[str], table: str, main_scale: int,
                         alpha: float, cells: Sequence[str], B: int, seed: int) -> pd.DataFrame:
    """The rows of :func:`counterfactual_main` (``keys`` = suite, arch, method, scale, cell)
    or :func:`counterfactual_per_task` (with ``task``): every model's rate per group and, for
    every method but the reference, its Delta vs the reference of the same arch (and suite,
    task, cell) with the seed-level bootstrap, the Newcombe interval and the paired test."""
    keys = list(keys)
    cols = keys + _CF_VALUES
    df = prepare_records(records)
    df = df[(df["scale"] == int(main_scale)) & df["cell"].isin(list(cells))]
    if not len(df):
        return empty_frame(cols)
    ref_keys = [k for k in keys if k not in ("method", "scale")]
    s = summarise(df, keys, alpha=alpha)
    groups = {k: g for k, g in df.groupby(keys, sort=False)}
    refs = {k: g for k, g in df[df["method"] == REFERENCE].groupby(ref_keys, sort=False)}
    rows = []
    for _, r in s.iterrows():
        gkey = tuple(r[k] for k in keys)
        a = groups[gkey]
        rkey = tuple(r[k] for k in ref_keys)
        row = {c: r[c] for c in keys + ["n_seeds", "k", "n", "rate", "sd"]}
        row.update(per_seed=_per_seed_text(a), ref_rate=math.nan, ref_per_seed="", gain=math.nan,
                   boot_lo=math.nan, boot_hi=math.nan, B=math.nan, pooled_diff=math.nan, lo=math.nan, hi=math.nan,
                   pairing="", n_pairs=0, method_only=math.nan, ref_only=math.nan, mcnemar_p=math.nan)
        ref = refs.get(rkey)
        if ref is not None:
            row["ref_rate"] = seed_mean_sd(_seed_counts(ref, ["method"])["rate"].to_numpy())[0]
            row["ref_per_seed"] = _per_seed_text(ref)
            if r["method"] != REFERENCE:
                parts = [r["method"], r["arch"], r["suite"]] + ([r["task"]] if "task" in keys else []) + [r["cell"]]
                row["gain"], row["boot_lo"], row["boot_hi"] = _boot(a, ref, B, _boot_seed(seed, table, *parts), alpha)
                row["B"] = int(B)
                row["pooled_diff"], row["lo"], row["hi"] = _newcombe_or_nan(
                    a["success"].sum(), len(a), ref["success"].sum(), len(ref), alpha)
                row.update(_paired_episodes(a, ref))
        rows.append(row)
    out = pd.DataFrame(rows, columns=cols)
    for c in ("B", "method_only", "ref_only"):
        out[c] = out[c].astype("Int64")
    return round_floats(sort_rows(out, keys))


def counterfactual_main(records: pd.DataFrame, main_scale: int = 100, alpha: float = 0.05,
                        cells: Sequence[str] = COUNTERFACTUAL_CELLS, B: int = 1000, seed: int = 0) -> pd.DataFrame:
    """Swap and Task success of every method at ``main_scale`` with the gain over Standard
    of the same architecture (paper Table counterfactual_main).

    All seeds of all models replay the *same* stored episodes, so the pooled rollouts are
    not independent draws and a pooled interval overstates the certainty of a mean over a
    few seeds.  The Delta's interval is therefore the paper's seed-level one:

    * ``gain`` = difference of the seed means, ``boot_lo``/``boot_hi`` its hierarchical
      bootstrap interval (seeds, then rollouts, ``B`` replicates, generator seeded with
      ``derive_seed(seed, "counterfactual_main", method, arch, suite, cell)``, as
      :func:`key_deltas` with its own table name);
    * ``per_seed`` / ``ref_per_seed``: the model's and the reference's successes per seed
      (``"k/n, ..."``), the values the mean is taken over;
    * ``pairing``, ``n_pairs``, ``method_only``, ``ref_only``, ``mcnemar_p``: the exact
      McNemar test on the episodes both models rolled out with the same seed index
      (:func:`_paired_episodes`);
    * ``pooled_diff``, ``lo``/``hi``: the Newcombe interval of the pooled difference, kept
      in the CSV for comparison (it treats the rollouts as independent)."""
    return _counterfactual_rows(records, ["suite", "arch", "method", "scale", "cell"], "counterfactual_main",
                                main_scale, alpha, cells, B, seed)


def counterfactual_per_task(records: pd.DataFrame, main_scale: int = 100, alpha: float = 0.05,
                            cells: Sequence[str] = COUNTERFACTUAL_CELLS, B: int = 1000, seed: int = 0) -> pd.DataFrame:
    """:func:`counterfactual_main` per task (suite, task, arch, method, scale, cell): a suite's
    mean can hide that its gain comes from one task.  The bootstrap generator is seeded with
    ``derive_seed(seed, "counterfactual_per_task", method, arch, suite, task, cell)``."""
    return _counterfactual_rows(records, ["suite", "task", "arch", "method", "scale", "cell"],
                                "counterfactual_per_task", main_scale, alpha, cells, B, seed)


def _mcnemar_text(r) -> str:
    """``"wins/losses, p"`` of the paired test (pairs only the method / only the reference
    succeeds on), empty without one."""
    if is_missing(r["mcnemar_p"]) or r["pairing"] in ("", "none"):
        return ""
    return f"{int(r['method_only'])}/{int(r['ref_only'])}, p {r['mcnemar_p']:.2g}"


def _counterfactual_display(tidy: pd.DataFrame, keys: Sequence[str]) -> pd.DataFrame:
    cells = in_order(tidy["cell"], CELLS) if len(tidy) else list(COUNTERFACTUAL_CELLS)
    keys = list(keys)

    def heads(lab):
        return [lab, f"{lab} per seed", f"Δ {lab} [seed CI]", f"{lab} wins/losses (McNemar p)"]
    if not len(tidy):
        return pd.DataFrame(columns=model_columns(pd.DataFrame(columns=keys)).columns.tolist()
                            + ([] if "task" not in keys else ["Task id"])
                            + [x for c in cells for x in heads(CELL_LABEL[c])])
    index, rows = [], []
    for k, g in tidy.groupby(keys, sort=False):
        index.append(dict(zip(keys, k)))
        row = {x: "" for c in cells for x in heads(CELL_LABEL.get(c, c))}
        for _, r in g.iterrows():
            lab = CELL_LABEL.get(r["cell"], r["cell"])
            h = heads(lab)
            row[h[0]] = fmt_pct(r["rate"])
            row[h[1]] = r["per_seed"]
            row[h[2]] = delta_text(r["gain"], r["boot_lo"], r["boot_hi"])
            row[h[3]] = _mcnemar_text(r)
        rows.append(row)
    idx = pd.DataFrame(index)
    left = model_columns(idx)
    if "task" in keys:
        left.insert(1, "Task id", idx["task"])
    return pd.concat([left, pd.DataFrame(rows)], axis=1)


def counterfactual_main_display(tidy: pd.DataFrame) -> pd.DataFrame:
    """Per model: each cell's rate (mean over seeds), its per-seed successes, the Delta over
    Standard with the seed-level bootstrap interval, and the discordant episodes with the
    McNemar p-value; the Newcombe interval stays in the CSV."""
    return _counterfactual_display(tidy, ["suite", "arch", "method", "scale"])


def counterfactual_per_task_display(tidy: pd.DataFrame) -> pd.DataFrame:
    """:func:`counterfactual_main_display` with a row per task."""
    return _counterfactual_display(tidy, ["suite", "task", "arch", "method", "scale"])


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
    return round_floats(sort_rows(out, ["arch", "suite", "cell"]))


def decomposition_display(tidy: pd.DataFrame) -> pd.DataFrame:
    out = pd.DataFrame({
        "Arch": tidy["arch"].map(lambda s: ARCH_LABEL.get(s, s)),
        "Suite": tidy["suite"].map(lambda s: SUITE_LABEL.get(s, s)),
        "Cell": tidy["cell"].map(lambda s: CELL_LABEL.get(s, s)),
        "Standard": tidy["standard"].map(fmt_pct),
        "ECT data": tidy["ect_data"].map(fmt_pct),
        "ECT data + ECT loss": tidy["ect_loss"].map(fmt_pct),
        "Δdata [CI]": [delta_text(*v) for v in tidy[["delta_data", "delta_data_lo", "delta_data_hi"]]
                           .itertuples(index=False, name=None)],
        "Δloss [CI]": [delta_text(*v) for v in tidy[["delta_loss", "delta_loss_lo", "delta_loss_hi"]]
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
        return empty_frame(cols)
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
    return round_floats(sort_rows(out, keys))


def per_seed_display(tidy: pd.DataFrame) -> pd.DataFrame:
    out = model_columns(tidy)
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
        for method in in_order(g["method"], METHOD_ORDER):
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
    return round_floats(sort_rows(out, ["arch", "suite", "method", "cell"]))


def key_deltas_display(tidy: pd.DataFrame) -> pd.DataFrame:
    keys = ["arch", "suite", "method"]
    present = in_order(tidy["cell"], CELLS) if len(tidy) else ["swap", "id"]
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
    return round_floats(sort_rows(out, keys, scale_descending=False))


def sweep_display(tidy: pd.DataFrame) -> pd.DataFrame:
    if not len(tidy):
        return pd.DataFrame(columns=["Arch", "Suite"])
    cells = in_order(tidy["cell"], CELLS)
    scales = sorted(int(s) for s in tidy["scale"].unique())
    cols = [(c, s) for c in cells for s in scales]
    rows = []
    for (arch, suite), g in tidy.groupby(["arch", "suite"], sort=False):
        by = {(r["cell"], int(r["scale"])): r for _, r in g.iterrows()}
        row = {"Arch": ARCH_LABEL.get(arch, arch), "Suite": SUITE_LABEL.get(suite, suite)}
        for c, s in cols:
            r = by.get((c, s))
            row[f"{CELL_LABEL.get(c, c)} {s}%"] = "" if r is None else rate_text(r["rate"], r["lo"], r["hi"])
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
        return empty_frame(cols)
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
    return round_floats(sort_rows(out, ["suite", "method", "scale", "cell"]))


def cross_arch_display(tidy: pd.DataFrame) -> pd.DataFrame:
    a1, a2 = tidy.columns[4], tidy.columns[6]
    out = model_columns(tidy[["suite", "method", "scale"]])
    out["Cell"] = tidy["cell"].map(lambda s: CELL_LABEL.get(s, s))
    out[ARCH_LABEL.get(a1, a1)] = tidy[a1].map(fmt_pct)
    out[ARCH_LABEL.get(a2, a2)] = tidy[a2].map(fmt_pct)
    out[f"Δ ({a1} - {a2}) [CI]"] = [delta_text(*v) for v in tidy[["diff", "lo", "hi"]]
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
        return empty_frame(cols)
    df = prepare_records(labels, ("arch", "method", "scale", "seed", "suite", "cell", "coarse_label"))
    keys = ["suite", "arch", "method", "scale", "cell"]
    rows = label_share_rows(df, keys, combined={"retrieval_like": ("source_retrieval", "other_task_retrieval")},
                            alpha=alpha)
    out = pd.DataFrame([{**r, "aggregate": r["label"] == "retrieval_like"} for r in rows], columns=cols)
    return round_floats(sort_rows(out, keys + ["label"]))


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
            row.append("" if r is None else f"{int(r['k'])}/{int(r['n'])} ({rate_text(r['share'], r['lo'], r['hi'])})")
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
    return round_floats(sort_rows(out, keys + ["rule"]))


def source_completion_display(tidy: pd.DataFrame) -> pd.DataFrame:
    out = model_columns(tidy[["suite", "arch", "method", "scale"]])
    out["Cell"] = tidy["cell"].map(lambda s: CELL_LABEL.get(s, s))
    out["Rule"] = tidy["rule"]
    out["N"] = tidy["n"].astype("int64")
    out["Source completion"] = [rate_text(*v) for v in tidy[["source_rate", "source_lo", "source_hi"]]
                                .itertuples(index=False, name=None)]
    out["NN source"] = [rate_text(*v) for v in tidy[["nn_source_rate", "nn_lo", "nn_hi"]]
                        .itertuples(index=False, name=None)]
    return out.reset_index(drop=True)


def _tables() -> dict:
    from .registry import paper_tables, resolve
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
    from .registry import artifact
    kw = {k: params[k] for k in artifact(name).params if k in params and params[k] is not None}
    tidy = builder(*args, **kw)
    level = f"{100 * (1 - float(params.get('alpha') or 0.05)):g}%"
    write_table(tidy, display(tidy), outputs["csv"], outputs["md"], outputs["tex"],
                caption=caption.format(level=level), label=f"tab:{name}")
    return tidy
