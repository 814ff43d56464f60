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
imitation start, the last point the final weights.  Where the job's paired baseline is
given (``start_curve.csv`` of :func:`ectlab.rl.loop.run_start_curve`: the frozen start on
the same episodes and chain noise), it is drawn dashed beside it.

Training-time gain (:func:`rl_training_table`).  Per RL job, the successes of the RL policy
and of the frozen start on the same episodes, pooled over the later half of the rollouts
(updates ``ceil(U/2) .. U``, the final rollout included): both rates with Wilson intervals,
RL - start with Newcombe's interval for paired data (:func:`ectlab.stats.newcombe_paired`,
method 10: the pairs are positively correlated, which the independent-samples interval
ignores), the discordant episodes (RL only / start only) and the exact McNemar p-value on
them.  The paired comparison removes the scene-to-scene spread of
training-time success (with 40 episodes an update's Wilson half-width is about 13 points).
"""
from __future__ import annotations

import math
import os
from typing import Sequence

import numpy as np
import pandas as pd

from ..eval.cells import CELLS
from ..stats import newcombe, newcombe_paired, wilson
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
                     alpha: float = 0.05, start_files: Sequence[str] | None = None) -> pd.DataFrame:
    """Training-time success per update, one line per RL job (shaded: Wilson interval), and
    dashed the frozen start on the same episodes where ``start_files`` are given; writes
    ``out`` and returns the plotted frame (``curve``: "rl" or "start")."""
    df = read_curves(curve_files, models, alpha).assign(curve="rl")
    start = read_curves(start_files, models, alpha).assign(curve="start") if start_files else None
    plt = _plt()
    fig, ax = plt.subplots(figsize=(5.2, 3.4), dpi=100)
    for (arch, method, scale, seed), g in df.groupby(["arch", "method", "scale", "seed"], sort=False):
        col = _model_color(method, scale)
        label = f"{ARCH_LABEL.get(arch, arch)} {METHOD_LABEL.get(method, method)} seed {seed}"
        ax.plot(g["update"], 100 * g["success_rate"], marker="o", ms=3, color=col, label=label)
        ax.fill_between(g["update"], 100 * g["lo"], 100 * g["hi"], color=col, alpha=0.15, lw=0)
        if start is not None:
            h = start[(start.arch == arch) & (start.method == method) & (start.scale == scale) & (start.seed == seed)]
            ax.plot(h["update"], 100 * h["success_rate"], ls="--", lw=1, color=col, label=label + ", frozen start")
    from matplotlib.ticker import MaxNLocator
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))      # updates are whole numbers
    ax.set_xlabel("PPO update (0: imitation start)")
    ax.set_ylabel("training-time success (%)")
    ax.set_ylim(0, 100)
    ax.grid(alpha=0.3)
    if len(df):
        ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    _save(fig, [out])
    return df if start is None else pd.concat([df, start], ignore_index=True)


# ----------------------------------------------------------------------------- training-time gain
TRAINING_COLUMNS = ["arch", "method", "scale", "seed", "updates", "from_update", "n", "k_rl", "rate_rl", "lo_rl",
                    "hi_rl", "k_start", "rate_start", "lo_start", "hi_start", "delta", "delta_lo", "delta_hi",
                    "rl_only", "start_only", "mcnemar_p"]


def _read_curve(path: str) -> pd.DataFrame:
    c = pd.read_csv(path, dtype={"outcomes": str})
    if "outcomes" not in c:
        raise ValueError(f"{path}: no outcomes column (a curve written before per-episode outcomes were kept)")
    return c


def rl_training_table(curve_files: Sequence[str], start_files: Sequence[str], models: Sequence[tuple],
                      alpha: float = 0.05) -> pd.DataFrame:
    """The tidy training-time gain table (module docstring); ``models`` as :func:`read_curves`."""
    from statsmodels.stats.contingency_tables import mcnemar
    rows = []
    for cp, sp, (arch, method, scale, seed) in zip(curve_files, start_files, models):
        rl, st = _read_curve(cp), _read_curve(sp)
        u_max = int(rl["update"].max())
        lo_u = math.ceil(u_max / 2)
        a = rl[rl["update"] >= lo_u].set_index("update")
        b = st[st["update"] >= lo_u].set_index("update")
        if list(a.index) != list(b.index):
            raise ValueError(f"{cp} and {sp}: the curves cover different updates ({list(a.index)} vs {list(b.index)})")
        x, y = [], []
        for u in a.index:
            oa, ob = str(a.loc[u, "outcomes"]), str(b.loc[u, "outcomes"])
            if len(oa) != len(ob) or len(oa) != int(a.loc[u, "episodes"]):
                raise ValueError(f"{cp}, {sp}: update {u} has {len(oa)} and {len(ob)} outcomes for "
                                 f"{int(a.loc[u, 'episodes'])} episodes")
            x += [c == "1" for c in oa]
            y += [c == "1" for c in ob]
        x, y = np.asarray(x), np.asarray(y)
        n, k1, k2 = len(x), int(x.sum()), int(y.sum())
        if n == 0:
            continue
        r1, l1, h1 = wilson(k1, n, alpha)
        r2, l2, h2 = wilson(k2, n, alpha)
        d, dl, dh = newcombe_paired(x, y, alpha)
        b10, b01 = int((x & ~y).sum()), int((~x & y).sum())
        p = float(mcnemar([[0, b10], [b01, 0]], exact=True).pvalue) if b10 + b01 else 1.0
        rows.append({"arch": arch, "method": method, "scale": int(scale), "seed": int(seed), "updates": u_max,
                     "from_update": lo_u, "n": n, "k_rl": k1, "rate_rl": r1, "lo_rl": l1, "hi_rl": h1,
                     "k_start": k2, "rate_start": r2, "lo_start": l2, "hi_start": h2, "delta": d, "delta_lo": dl,
                     "delta_hi": dh, "rl_only": b10, "start_only": b01, "mcnemar_p": p})
    if not rows:
        return empty_frame(TRAINING_COLUMNS)
    return round_floats(pd.DataFrame(rows)[TRAINING_COLUMNS])


def write_rl_training_table(curve_files: Sequence[str], start_files: Sequence[str], models: Sequence[tuple],
                            csv: str, md: str, tex: str, alpha: float = 0.05) -> pd.DataFrame:
    """Write the training-time gain table (CSV tidy, Markdown and LaTeX display); returns the tidy frame."""
    tidy = rl_training_table(curve_files, start_files, models, alpha)
    disp = pd.DataFrame([{
        "Arch": ARCH_LABEL.get(r.arch, r.arch), "Model": METHOD_LABEL.get(r.method, r.method), "Seed": int(r.seed),
        "Updates": f"{int(r.from_update)}-{int(r.updates)}", "Episodes": int(r.n),
        "Start": rate_text(r.rate_start, r.lo_start, r.hi_start), "RL": rate_text(r.rate_rl, r.lo_rl, r.hi_rl),
        "RL - start": delta_text(r.delta, r.delta_lo, r.delta_hi),
        "RL only / start only": f"{int(r.rl_only)} / {int(r.start_only)}", "McNemar p": f"{r.mcnemar_p:.3f}",
    } for r in tidy.itertuples()])
    level = f"{100 * (1 - alpha):g}%"
    write_table(tidy, disp, csv, md, tex,
                caption=f"Training-time success (%) of the RL policy and of the frozen imitation start on the same "
                        f"episodes (the later half of the rollouts) [{level} Wilson]; RL - start [{level} paired Newcombe]; "
                        f"discordant episodes and the exact McNemar p-value.", label="tab:rl_training")
    return tidy
