"""The paper's result figures from the evaluation records (matplotlib Agg, PNG and PDF
without timestamps, via :func:`ectlab.data.figures.save_figure`, which also draws the figures of
stages 1-3).

* :func:`cell_success_figure` -- success per suite and cell, nuisance cells then
  counterfactual cells (shaded), one bar per model with Wilson error bars (paper Fig.
  human_rollout_labels, left);
* :func:`ect_gains_figure` -- gain of each ECT method over Standard of the same
  architecture per suite and cell, Newcombe error bars;
* :func:`trajectory_envelope_figure` -- executed EEF paths (top-down x-y) of perturbed
  (Swap / Task) rollouts over the envelope of the training demonstrations of the source
  task and, where one exists, of the changed task (paper Fig. goal_trajectory_distribution);
* :func:`label_composition_figure` -- automatic coarse behaviour labels per cell and model
  as stacked bars (paper Fig. human_rollout_labels, right).

All functions take DataFrames (records as in :mod:`ectlab.report.records`) and a list of
output paths (``.png`` / ``.pdf``); :func:`make_figure` reads the workflow's files.
"""
from __future__ import annotations

import json
import os
from typing import Mapping, Sequence

import numpy as np
import pandas as pd

from ..eval.cells import CELL_INFO, CELLS, COUNTERFACTUAL_CELLS, NUISANCE_CELLS
from ..eval.labels import COARSE_LABELS
from ..data.figures import save_figure
from .formatting import ARCH_ORDER, CELL_LABEL, COARSE_LABEL_TEXT, METHOD_LABEL, SUITE_LABEL, SUITE_ORDER, in_order
from .records import TABLE_COLUMNS, model_keys, prepare_records, read_labels, read_records
from .registry import paper_figures
from .tables import REFERENCE, counterfactual_main, five_cell, label_shares

__all__ = ["cell_success_figure", "ect_gains_figure", "trajectory_envelope_figure", "label_composition_figure",
           "envelope", "medoid", "make_figure", "FIGURES"]

METHOD_COLOR = {"standard": "tab:blue", "ect_data": "tab:orange", "ect_loss": "tab:green",
                "original_ect_loss": "tab:purple",
                "ect_obj_data": "tab:red", "ect_obj_loss": "tab:brown"}
LABEL_COLOR = {"correct": "#4c9a2a", "near_correct": "#a6d48a", "source_retrieval": "#3b6fb6", "other_task_retrieval": "#e39b2d",
               "collapse": "#9a9a9a"}
ENVELOPE_RESAMPLE = 50
ENVELOPE_QUANTILE = 0.8       # the paper's 80th-percentile envelope
DPI = 100


def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _save(fig, outputs: Sequence[str]) -> None:
    plt = _plt()
    for p in outputs:
        os.makedirs(os.path.dirname(os.fspath(p)) or ".", exist_ok=True)
        save_figure(fig, os.fspath(p))
    plt.close(fig)


def _model_color(method: str, scale: int):
    from matplotlib.colors import to_rgb
    base = np.array(to_rgb(METHOD_COLOR.get(method, "tab:gray")))
    w = 0.55 * (1.0 - min(int(scale), 100) / 100.0)       # smaller data scale: lighter
    return tuple(base * (1 - w) + w)


def _model_name(arch: str, method: str, scale: int) -> str:
    s = f"{arch} {METHOD_LABEL.get(method, method)}"
    return s if int(scale) == 100 else f"{s} ({int(scale)}%)"


def _model_short(arch: str, method: str, scale: int) -> str:
    m = {"standard": "std", "ect_data": "data", "ect_loss": "loss", "original_ect_loss": "nat",
         "ect_obj_data": "objdata", "ect_obj_loss": "objloss"}.get(method, method)
    return f"{arch[0]}:{m}" + ("" if int(scale) == 100 else f"{int(scale)}")


def _cell_order(cells) -> list[str]:
    """Nuisance cells first, then counterfactual cells (each in CELLS order)."""
    cells = set(cells)
    return [c for c in NUISANCE_CELLS if c in cells] + [c for c in COUNTERFACTUAL_CELLS if c in cells] + \
        sorted(c for c in cells if c not in CELL_INFO)


def _shade_counterfactual(ax, cells: Sequence[str], width: float = 1.0) -> None:
    cf = [i for i, c in enumerate(cells) if c in CELL_INFO and CELL_INFO[c].counterfactual]
    if cf:
        ax.axvspan(min(cf) - 0.5 * width, max(cf) + 0.5 * width, color="0.92", zorder=0, lw=0)


def _empty_axes(ax, text="no records") -> None:
    ax.text(0.5, 0.5, text, ha="center", va="center", transform=ax.transAxes, fontsize=8, color="0.4")
    ax.set_xticks([])
    ax.set_yticks([])


def _legend_below(fig, axes) -> None:
    """One legend for all panels, below them (handles of the first panel that has any)."""
    handles, labels = [], []
    for ax in axes:
        h, lab = ax.get_legend_handles_labels()
        for a, b in zip(h, lab):
            if b not in labels:
                handles.append(a)
                labels.append(b)
    if not handles:
        fig.tight_layout()
        return
    ncol = min(len(handles), 4)
    rows = -(-len(handles) // ncol)
    h = fig.get_size_inches()[1]
    bottom = min(0.45, (0.12 + 0.16 * rows) / h)
    fig.legend(handles, labels, loc="lower center", ncol=ncol, fontsize=6, frameon=False)
    fig.tight_layout(rect=(0, bottom, 1, 1))


def _suite_axes(suites: Sequence[str], height: float = 3.0, width: float = 3.3):
    plt = _plt()
    n = max(1, len(suites))
    fig, axes = plt.subplots(1, n, figsize=(width * n, height), dpi=DPI, squeeze=False)
    return fig, list(axes[0])


def _cell_bars(ax, m: pd.DataFrame, cells: Sequence[str], value: str, j: int, width: float,
               model: tuple[str, str, int], label: str) -> None:
    """Model ``j``'s bars of a grouped bar chart over ``cells``: 100 * column ``value`` of
    each cell in ``m`` (indexed by cell) with the error bar to columns ``lo`` / ``hi``, in the
    model's colour, hatched for the second architecture; nothing if ``m`` has no cell."""
    arch, method, scale = model
    xs, ys, lo, hi = [], [], [], []
    for i, c in enumerate(cells):
        if c in m.index:
            r = m.loc[c]
            xs.append(i - 0.4 + width * (j + 0.5))
            ys.append(100 * r[value])
            lo.append(100 * (r[value] - r["lo"]))
            hi.append(100 * (r["hi"] - r[value]))
    if xs:
        ax.bar(xs, ys, width=width * 0.95, color=_model_color(method, scale),
               hatch="//" if arch != ARCH_ORDER[0] else None, edgecolor="0.25", lw=0.3,
               yerr=[lo, hi], error_kw={"elinewidth": 0.6, "capsize": 1.5}, label=label)


# ----------------------------------------------------------------------------- success per cell
def cell_success_figure(records: pd.DataFrame, outputs: Sequence[str], alpha: float = 0.05) -> None:
    """Success (pooled over seeds) per suite and cell with Wilson error bars, one bar per
    model; nuisance cells left, counterfactual cells (shaded) right."""
    plt = _plt()
    t = five_cell(records, alpha=alpha) if len(records) else pd.DataFrame(columns=["suite"])
    suites = in_order(t["suite"], SUITE_ORDER) if len(t) else []
    fig, axes = _suite_axes(suites or ["-"])
    models = model_keys(t) if len(t) else []
    for ax, suite in zip(axes, suites or [None]):
        if suite is None:
            _empty_axes(ax)
            continue
        d = t[t["suite"] == suite]
        cells = _cell_order(d["cell"])
        width = 0.8 / max(1, len(models))
        _shade_counterfactual(ax, cells)
        for j, (arch, method, scale) in enumerate(models):
            m = d[(d["arch"] == arch) & (d["method"] == method) & (d["scale"] == scale)].set_index("cell")
            _cell_bars(ax, m, cells, "pooled", j, width, (arch, method, scale), _model_name(arch, method, scale))
        ax.set_xticks(range(len(cells)))
        ax.set_xticklabels([CELL_LABEL.get(c, c) for c in cells], fontsize=7)
        ax.set_ylim(0, 112)
        ax.set_yticks([0, 25, 50, 75, 100])
        ax.set_title(SUITE_LABEL.get(suite, suite), fontsize=9)
        ax.tick_params(labelsize=7)
        n_nuis = sum(1 for c in cells if c in NUISANCE_CELLS)
        if 0 < n_nuis < len(cells):
            ax.text((n_nuis - 1) / 2, 104, "nuisance", ha="center", fontsize=6, color="0.35")
            ax.text((n_nuis + len(cells) - 1) / 2, 104, "counterfactual", ha="center", fontsize=6, color="0.35")
    axes[0].set_ylabel(f"success (%), {100 * (1 - alpha):g}% Wilson CI", fontsize=8)
    _legend_below(fig, axes)
    _save(fig, outputs)


# ----------------------------------------------------------------------------- ECT gains
def ect_gains_figure(records: pd.DataFrame, outputs: Sequence[str], main_scale: int = 100,
                     alpha: float = 0.05) -> None:
    """Gain (percentage points) of every ECT method over Standard of the same architecture
    at ``main_scale``, per suite and cell, with Newcombe error bars (pooled rollouts)."""
    plt = _plt()
    g = counterfactual_main(records, main_scale=main_scale, alpha=alpha, cells=CELLS) if len(records) else \
        pd.DataFrame(columns=["suite", "gain"])
    g = g[g["gain"].notna()] if len(g) else g
    suites = in_order(g["suite"], SUITE_ORDER) if len(g) else []
    fig, axes = _suite_axes(suites or ["-"])
    models = model_keys(g) if len(g) else []
    for ax, suite in zip(axes, suites or [None]):
        if suite is None:
            _empty_axes(ax, "no ECT model with a Standard reference")
            continue
        d = g[g["suite"] == suite]
        cells = _cell_order(d["cell"])
        width = 0.8 / max(1, len(models))
        _shade_counterfactual(ax, cells)
        ax.axhline(0, color="0.3", lw=0.6)
        for j, (arch, method, scale) in enumerate(models):
            m = d[(d["arch"] == arch) & (d["method"] == method)].set_index("cell")
            _cell_bars(ax, m, cells, "pooled_diff", j, width, (arch, method, scale),
                       f"{arch} {METHOD_LABEL.get(method, method)} - {METHOD_LABEL[REFERENCE]}")
        ax.set_xticks(range(len(cells)))
        ax.set_xticklabels([CELL_LABEL.get(c, c) for c in cells], fontsize=7)
        ax.set_ylim(-105, 105)
        ax.set_title(SUITE_LABEL.get(suite, suite), fontsize=9)
        ax.tick_params(labelsize=7)
    axes[0].set_ylabel(f"gain over Standard (pp), {100 * (1 - alpha):g}% Newcombe CI", fontsize=8)
    _legend_below(fig, axes)
    _save(fig, outputs)


# ----------------------------------------------------------------------------- trajectories
def _resample(x: np.ndarray, n: int) -> np.ndarray:
    x = np.asarray(x, dtype=float)
    if len(x) == 1:
        return np.repeat(x, n, axis=0)
    src = np.linspace(0.0, 1.0, len(x))
    dst = np.linspace(0.0, 1.0, n)
    return np.stack([np.interp(dst, src, x[:, k]) for k in range(x.shape[1])], axis=1)


def envelope(paths: Sequence[np.ndarray], n: int = ENVELOPE_RESAMPLE,
             q: float = ENVELOPE_QUANTILE) -> tuple[np.ndarray, np.ndarray]:
    """Mean path (n, D) of time-normalised paths and, per sample, the ``q``-quantile of
    the paths' distance to it (the envelope radius, (n,))."""
    arr = np.stack([_resample(p, n) for p in paths])          # (K, n, D)
    mean = arr.mean(axis=0)
    r = np.quantile(np.linalg.norm(arr - mean[None], axis=2), q, axis=0)
    return mean, r


def medoid(paths: Sequence[np.ndarray], n: int = ENVELOPE_RESAMPLE) -> int:
    """Index of the path with the smallest summed RMS distance to the others (first on ties)."""
    arr = np.stack([_resample(p, n) for p in paths])
    d = np.sqrt(np.mean(np.sum((arr[:, None] - arr[None]) ** 2, axis=3), axis=2))
    return int(np.argmin(d.sum(axis=1)))


def _record_path(traj) -> np.ndarray:
    return np.asarray([list(r)[:3] for r in traj], dtype=float)


def _draw_envelope(ax, mean: np.ndarray, r: np.ndarray, color, label: str, lim) -> None:
    """Fill the union of the discs of radius r[t] around mean[t] (densely interpolated, so
    the band is a continuous tube) on a grid over ``lim``."""
    (x0, x1), (y0, y1) = lim
    dense = np.linspace(0.0, 1.0, 8 * len(mean))
    src = np.linspace(0.0, 1.0, len(mean))
    mean = np.stack([np.interp(dense, src, mean[:, k]) for k in range(2)], axis=1)
    r = np.interp(dense, src, r)
    X, Y = np.meshgrid(np.linspace(x0, x1, 240), np.linspace(y0, y1, 240))
    inside = np.zeros(X.shape, dtype=bool)
    for (cx, cy), rad in zip(mean[:, :2], np.maximum(r, 1e-3)):
        inside |= (X - cx) ** 2 + (Y - cy) ** 2 <= rad * rad
    inside = inside.astype(float)
    ax.contourf(X, Y, inside, levels=[0.5, 1.5], colors=[color], alpha=0.22)
    ax.contour(X, Y, inside, levels=[0.5], colors=[color], linewidths=0.6)
    ax.plot(mean[:, 0], mean[:, 1], ls="--", color=color, lw=0.8, label=label)


def _demo_paths(demo_files: Sequence[str], subsets: Mapping | None, scale: int) -> dict[str, dict]:
    """{task: {"suite", "goals", "paths": [(T, 3) EEF positions]}} of the training pool."""
    from ..io import as_str as s
    from ..io import demo_names, open_demo_file
    pool = None
    if subsets is not None:
        pool = {os.path.normpath(k): set(v) for k, v in subsets.get(str(int(scale)), {}).items()}
    out = {}
    for p in sorted({os.path.normpath(os.fspath(p)) for p in demo_files}):
        keep = None if pool is None else pool.get(p)
        with open_demo_file(p) as f:
            task = s(f.attrs["task"])
            goals = json.loads(s(f.attrs["goals"])) if "goals" in f.attrs else None
            paths = []
            for name in demo_names(f):
                if keep is not None and name not in keep:
                    continue
                paths.append(f["data"][name]["obs/ee_pos"][()].astype(float))
            out[task] = {"suite": s(f.attrs["suite"]), "goals": goals, "paths": paths}
    return out


def _changed_task(rows: pd.DataFrame, source: str, demos: Mapping[str, dict],
                  labels: pd.DataFrame | None) -> tuple[str | None, str]:
    """The demonstrated task the perturbed rollouts were asked for (goal match), else the
    nearest other demonstrated task most often retrieved (automatic NN labels)."""
    if "goals" in rows.columns:
        wanted = {json.dumps(json.loads(g)) for g in rows["goals"] if isinstance(g, str)}
        for task in sorted(demos):
            d = demos[task]
            if task != source and d["goals"] is not None and json.dumps(d["goals"]) in wanted:
                return task, "changed task"
    if labels is not None and len(labels) and "nn_task_euclid" in labels.columns:
        keys = ["arch", "method", "scale", "seed", "suite", "task", "cell", "episode"]
        m = rows[keys].merge(labels[keys + ["nn_task_euclid"]], on=keys, how="inner")
        other = m[(m["nn_task_euclid"] != source) & m["nn_task_euclid"].isin(list(demos))]["nn_task_euclid"]
        if len(other):
            counts = other.value_counts()
            best = sorted(counts.index[counts == counts.max()])[0]
            return str(best), "nearest other task (NN)"
    return None, ""


def trajectory_envelope_figure(records: pd.DataFrame, demo_files: Sequence[str], outputs: Sequence[str],
                               labels: pd.DataFrame | None = None, subsets: Mapping | str | None = None,
                               main_scale: int = 100, cells: Sequence[str] = COUNTERFACTUAL_CELLS,
                               q: float = ENVELOPE_QUANTILE) -> None:
    """One panel per suite x counterfactual cell, for the suite's first task with rollouts:
    the ``q`` envelope (top-down x-y) of the source task's training demos, of the changed
    task's demos where one exists (see :func:`_changed_task`), and every model's executed
    EEF paths at ``main_scale`` (thin) with its medoid rollout (bold)."""
    plt = _plt()
    if isinstance(subsets, (str, os.PathLike)):
        with open(subsets) as fh:
            subsets = json.load(fh)
    df = prepare_records(records) if len(records) else records
    if len(df):
        df = df[df["cell"].isin(list(cells)) & (df["scale"] == int(main_scale))]
    lab = prepare_records(labels, ("arch", "method", "scale", "seed", "suite", "task", "cell", "episode")) \
        if labels is not None and len(labels) else None
    demos = _demo_paths(demo_files, subsets, main_scale)
    suites = in_order(df["suite"], SUITE_ORDER) if len(df) else []
    cols = [c for c in cells if len(df) and (df["cell"] == c).any()]
    nrow, ncol = max(1, len(suites)), max(1, len(cols))
    fig, axes = plt.subplots(nrow, ncol, figsize=(3.4 * ncol, 3.1 * nrow), dpi=DPI, squeeze=False)
    if not suites:
        _empty_axes(axes[0][0], "no perturbed rollouts")
    models = model_keys(df) if len(df) else []
    for i, suite in enumerate(suites):
        for j, cell in enumerate(cols):
            ax = axes[i][j]
            d = df[(df["suite"] == suite) & (df["cell"] == cell)]
            tasks = [t for t in sorted(d["task"].unique()) if t in demos] or sorted(d["task"].unique())
            if not len(d) or not tasks:
                _empty_axes(ax)
                continue
            task = tasks[0]
            d = d[d["task"] == task]
            changed, how = _changed_task(d, task, demos, lab)
            pts = [_record_path(t) for t in d["traj"]]
            env = []
            for name, color, text in ((task, "0.45", f"source {task}"),
                                      (changed, "tab:purple", f"{how} {changed}")):
                if name is not None and name in demos and demos[name]["paths"]:
                    env.append((envelope(demos[name]["paths"], q=q), color, text))
            allxy = np.concatenate([p[:, :2] for p in pts] + [m[:, :2] for (m, _), _, _ in env])
            pad = 0.04 + max([float(r.max()) for (_, r), _, _ in env] + [0.0])
            lim = ((float(allxy[:, 0].min()) - pad, float(allxy[:, 0].max()) + pad),
                   (float(allxy[:, 1].min()) - pad, float(allxy[:, 1].max()) + pad))
            for (mean, r), color, text in env:
                _draw_envelope(ax, mean, r, color, text, lim)
            for arch, method, scale in models:
                m = d[(d["arch"] == arch) & (d["method"] == method)]
                if not len(m):
                    continue
                paths = [_record_path(t) for t in m["traj"]]
                color = _model_color(method, scale)
                ls = "-" if arch == ARCH_ORDER[0] else ":"
                for p in paths:
                    ax.plot(p[:, 0], p[:, 1], ls=ls, color=color, lw=0.4, alpha=0.35)
                k = medoid(paths)
                ax.plot(paths[k][:, 0], paths[k][:, 1], ls=ls, color=color, lw=1.6,
                        label=f"{_model_name(arch, method, scale)} (medoid of {len(paths)})")
                ax.plot(paths[k][-1, 0], paths[k][-1, 1], "o", color=color, ms=3)
            ax.set_xlim(*lim[0])
            ax.set_ylim(*lim[1])
            ax.set_aspect("equal", adjustable="box")
            ax.set_title(f"{SUITE_LABEL.get(suite, suite)} {CELL_LABEL.get(cell, cell)}: {task}", fontsize=8)
            ax.set_xlabel("x (m)", fontsize=7)
            ax.set_ylabel("y (m)", fontsize=7)
            ax.tick_params(labelsize=6)
            ax.legend(fontsize=5, loc="best", framealpha=0.85)
    fig.tight_layout()
    _save(fig, outputs)


# ----------------------------------------------------------------------------- label composition
def label_composition_figure(labels: pd.DataFrame, outputs: Sequence[str], alpha: float = 0.05) -> None:
    """Stacked shares of the automatic coarse labels per suite, cell and model."""
    plt = _plt()
    t = label_shares(labels, alpha=alpha) if labels is not None and len(labels) else pd.DataFrame(
        columns=["suite"])
    t = t[~t["aggregate"].astype(bool)] if len(t) else t
    suites = in_order(t["suite"], SUITE_ORDER) if len(t) else []
    fig, axes = _suite_axes(suites or ["-"], height=3.3, width=4.0)
    models = model_keys(t) if len(t) else []
    for ax, suite in zip(axes, suites or [None]):
        if suite is None:
            _empty_axes(ax, "no labels")
            continue
        d = t[t["suite"] == suite]
        cells = _cell_order(d["cell"])
        x, ticks, tick_labels = 0.0, [], []
        spans = []
        for c in cells:
            start = x
            for arch, method, scale in models:
                m = d[(d["cell"] == c) & (d["arch"] == arch) & (d["method"] == method) & (d["scale"] == scale)]
                if not len(m):
                    continue
                by = m.set_index("label")["share"]
                bottom = 0.0
                for lab in COARSE_LABELS:
                    v = 100 * float(by.get(lab, 0.0))
                    ax.bar(x, v, bottom=bottom, width=0.8, color=LABEL_COLOR[lab], edgecolor="white", lw=0.3)
                    bottom += v
                ticks.append(x)
                tick_labels.append(_model_short(arch, method, scale))
                x += 1.0
            if x > start:
                spans.append((c, start, x - 1.0))
            x += 0.6
        for c, a, b in spans:
            if c in CELL_INFO and CELL_INFO[c].counterfactual:
                ax.axvspan(a - 0.5, b + 0.5, color="0.92", zorder=0, lw=0)
            ax.text((a + b) / 2, 103, CELL_LABEL.get(c, c), ha="center", fontsize=7)
        ax.set_xticks(ticks)
        ax.set_xticklabels(tick_labels, rotation=90, fontsize=5.5)
        ax.set_ylim(0, 110)
        ax.set_yticks([0, 25, 50, 75, 100])
        ax.set_title(SUITE_LABEL.get(suite, suite), fontsize=9, pad=10)
        ax.tick_params(labelsize=7)
    axes[0].set_ylabel("share of rollouts (%)", fontsize=8)
    from matplotlib.patches import Patch
    handles = [Patch(color=LABEL_COLOR[lab], label=COARSE_LABEL_TEXT[lab]) for lab in COARSE_LABELS]
    fig.legend(handles=handles, loc="lower center", ncol=len(handles), fontsize=7, frameon=False)
    fig.tight_layout(rect=(0, 0.07, 1, 1))
    _save(fig, outputs)


# ----------------------------------------------------------------------------- workflow entry
FIGURES = tuple(a.name for a in paper_figures())     # ectlab.report.registry


def make_figure(name: str, *, outputs: Sequence[str], records: Sequence = (), labels: Sequence = (),
                demos: Sequence = (), subsets: str | None = None, main_scale: int = 100,
                alpha: float = 0.05) -> None:
    """Read the workflow's files and draw figure ``name`` (:data:`FIGURES`) to ``outputs``."""
    outputs = [os.fspath(p) for p in outputs]
    if name == "cell_success":
        cell_success_figure(read_records(records, TABLE_COLUMNS), outputs, alpha=alpha)
    elif name == "ect_gains":
        ect_gains_figure(read_records(records, TABLE_COLUMNS), outputs, main_scale=main_scale, alpha=alpha)
    elif name == "trajectory_envelope":
        rec = read_records(records, TABLE_COLUMNS + ("goals", "traj"))
        trajectory_envelope_figure(rec, list(demos), outputs, labels=read_labels(labels) if labels else None,
                                   subsets=subsets, main_scale=main_scale)
    elif name == "label_composition":
        label_composition_figure(read_labels(labels), outputs, alpha=alpha)
    else:
        raise ValueError(f"unknown figure {name!r}; known: {FIGURES}")
