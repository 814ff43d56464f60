"""RL post-training in the report (paper App. G.4): the before / after table (tab. pirl)
and the training-time success curves.

Table (:func:`pirl_table`).  Per suite, model (arch, method, scale) and cell: the
imitation model's success (``stage = "imitation"``, its records from the main evaluation)
and the RL model's (``stage = "rl"``), each the mean over seeds with the Wilson interval of
the rollouts pooled over seeds (:func:`ectlab.report.tables.summarise`), on the same stored
episodes; the RL rows also carry ``delta`` = RL - imitation (difference of the seed means)
with the Newcombe interval of the pooled difference.  Only the models that have RL records
appear.  The display has one row per suite, model and stage ("Standard", "Standard, then
RL", ...) and one column per cell.

Curves (:func:`rl_curves_figure`).  The training-time success of every RL job per update
(``curve.csv`` of :func:`ectlab.rl.loop.run_ppo`), with Wilson intervals; update 0 is the
imitation start, the last point the final weights.
"""
from __future__ import annotations

import math
import os
from typing import Sequence

import numpy as np
import pandas as pd

from ..eval.cells import CELLS
from ..stats import newcombe, wilson
from .figures import _model_color, _plt, _save
from .formatting import (ARCH_LABEL, CELL_LABEL, METHOD_LABEL, SUITE_LABEL, delta_text, empty_frame, in_order,
                         rate_text, round_floats, sort_rows, write_table)
from .records import prepare_records, read_records
from .tables import TABLE_COLUMNS, summarise

STAGES = ("imitation", "rl")
KEYS = ["suite", "arch", "method", "scale", "stage", "cell"]
COLUMNS = KEYS + ["n_seeds", "k", "n", "rate", "sd", "pooled", "lo", "hi", "delta", "delta_lo", "delta_hi"]


def pirl_table(before: pd.DataFrame, after: pd.DataFrame, alpha: float = 0.05) -> pd.DataFrame:
    """The tidy table (module docstring) from the imitation and the RL records."""
    b = prepare_records(before)
    a = prepare_records(after)
    if not len(a):
        return empty_frame(COLUMNS)
    models = set(map(tuple, a[["arch", "method", "scale", "seed"]].drop_duplicates().to_numpy().tolist()))
    keep = [tuple(r) in models for r in b[["arch", "method", "scale", "seed"]].to_numpy().tolist()]
    b = b[np.asarray(keep, dtype=bool)] if len(b) else b
    df = pd.concat([b.assign(stage="imitation"), a.assign(stage="rl")], ignore_index=True)
    out = summarise(df, KEYS, alpha=alpha)
    out = out.assign(delta=math.nan, delta_lo=math.nan, delta_hi=math.nan)
    idx = {tuple(r[k] for k in KEYS): i for i, r in out.iterrows()}
    for i, r in out.iterrows():
        if r["stage"] != "rl":
            continue
        j = idx.get((r["suite"], r["arch"], r["method"], r["scale"], "imitation", r["cell"]))
        if j is None:
            continue
        ref = out.loc[j]
        _, lo, hi = newcombe(int(r["k"]), int(r["n"]), int(ref["k"]), int(ref["n"]), alpha)
        out.loc[i, ["delta", "delta_lo", "delta_hi"]] = [r["rate"] - ref["rate"], lo, hi]
    return round_floats(sort_rows(out[COLUMNS], KEYS))


def _model_label(method: str, scale: int, stage: str, scales: set) -> str:
    name = METHOD_LABEL.get(method, method)
    if len(scales) > 1:
        name += f" {int(scale)}%"
    return name + (", then RL" if stage == "rl" else "")


def pirl_display(tidy: pd.DataFrame) -> pd.DataFrame:
    """One row per suite, arch, model and stage; one column per cell (rate [Wilson])."""
    if not len(tidy):
        return pd.DataFrame(columns=["Suite", "Arch", "Model"])
    cells = in_order(tidy["cell"], CELLS)
    scales = set(int(s) for s in tidy["scale"])
    rows = []
    for (suite, arch, method, scale, stage), g in tidy.groupby(["suite", "arch", "method", "scale", "stage"],
                                                               sort=False):
        by = {r["cell"]: r for _, r in g.iterrows()}
        row = {"Suite": SUITE_LABEL.get(suite, suite), "Arch": ARCH_LABEL.get(arch, arch),
               "Model": _model_label(method, scale, stage, scales)}
        for c in cells:
            r = by.get(c)
            row[CELL_LABEL.get(c, c)] = "" if r is None else rate_text(r["rate"], r["lo"], r["hi"])
        rows.append(row)
    return pd.DataFrame(rows)


def pirl_delta_display(tidy: pd.DataFrame) -> pd.DataFrame:
    """RL - imitation per suite, arch, model and cell (points, [Newcombe])."""
    t = tidy[tidy["stage"] == "rl"] if len(tidy) else tidy
    if not len(t):
        return pd.DataFrame(columns=["Suite", "Arch", "Model"])
    cells = in_order(t["cell"], CELLS)
    scales = set(int(s) for s in t["scale"])
    rows = []
    for (suite, arch, method, scale), g in t.groupby(["suite", "arch", "method", "scale"], sort=False):
        by = {r["cell"]: r for _, r in g.iterrows()}
        row = {"Suite": SUITE_LABEL.get(suite, suite), "Arch": ARCH_LABEL.get(arch, arch),
               "Model": _model_label(method, scale, "imitation", scales) + ": RL - imitation"}
        for c in cells:
            r = by.get(c)
            row[CELL_LABEL.get(c, c)] = "" if r is None else delta_text(r["delta"], r["delta_lo"], r["delta_hi"])
        rows.append(row)
    return pd.DataFrame(rows)


def write_pirl_table(before_files: Sequence[str], after_files: Sequence[str], csv: str, md: str, tex: str,
                     alpha: float = 0.05) -> pd.DataFrame:
    """Read both record sets, write the CSV (tidy), Markdown and LaTeX (before / after rows,
    then the differences); returns the tidy frame."""
    tidy = pirl_table(read_records(before_files, TABLE_COLUMNS), read_records(after_files, TABLE_COLUMNS), alpha)
    disp = pirl_display(tidy)
    delta = pirl_delta_display(tidy)
    both = pd.concat([disp, delta], ignore_index=True) if len(delta) else disp
    level = f"{100 * (1 - alpha):g}%"
    write_table(tidy, both.fillna(""), csv, md, tex,
                caption=f"Success (%) before (imitation) and after PPO post-training, per suite, model and cell: "
                        f"seed mean [{level} Wilson interval of the pooled rollouts]; last rows: RL - imitation "
                        f"(points) [{level} Newcombe interval].", label="tab:pirl")
    return tidy


# ----------------------------------------------------------------------------- curves
def read_curves(curve_files: Sequence[str], models: Sequence[tuple], alpha: float = 0.05) -> pd.DataFrame:
    """The curve rows of every job (``models``: its (arch, method, scale, seed), in the order
    of ``curve_files``) with Wilson intervals of each update's success."""
    frames = []
    for path, (arch, method, scale, seed) in zip(curve_files, models):
        c = pd.read_csv(path)
        c = c[["update", "episodes", "successes", "success_rate"]].copy()
        ci = [wilson(int(k), int(n), alpha) if n else (math.nan,) * 3 for k, n in zip(c.successes, c.episodes)]
        c["lo"] = [x[1] for x in ci]
        c["hi"] = [x[2] for x in ci]
        frames.append(c.assign(arch=arch, method=method, scale=int(scale), seed=int(seed)))
    if not frames:
        return empty_frame(["arch", "method", "scale", "seed", "update", "episodes", "successes", "success_rate",
                            "lo", "hi"])
    df = pd.concat(frames, ignore_index=True)
    return round_floats(df[["arch", "method", "scale", "seed", "update", "episodes", "successes", "success_rate",
                            "lo", "hi"]])


def rl_curves_figure(curve_files: Sequence[str], models: Sequence[tuple], out: str | os.PathLike,
                     alpha: float = 0.05) -> pd.DataFrame:
    """Training-time success per update, one line per RL job (shaded: Wilson interval); writes
    ``out`` and returns the plotted frame."""
    df = read_curves(curve_files, models, alpha)
    plt = _plt()
    fig, ax = plt.subplots(figsize=(5.2, 3.4), dpi=100)
    for (arch, method, scale, seed), g in df.groupby(["arch", "method", "scale", "seed"], sort=False):
        col = _model_color(method, scale)
        label = f"{ARCH_LABEL.get(arch, arch)} {METHOD_LABEL.get(method, method)} seed {seed}"
        ax.plot(g["update"], 100 * g["success_rate"], marker="o", ms=3, color=col, label=label)
        ax.fill_between(g["update"], 100 * g["lo"], 100 * g["hi"], color=col, alpha=0.15, lw=0)
    ax.set_xlabel("PPO update (0: imitation start)")
    ax.set_ylabel("training-time success (%)")
    ax.set_ylim(0, 100)
    ax.grid(alpha=0.3)
    if len(df):
        ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    _save(fig, [out])
    return df
