"""The layout study's table (paper Table beyond_libero) and its figure of layouts and cells.

Table.  Block ``ur5e`` (the top block, the fixed-budget study): rows Standard, Standard
on a quarter budget, ECT data, ECT data + ECT loss; columns ID, Paraphrase, Attribute,
Unseen pos., Unseen obj. + pos., Swap.  The ECT rows' Swap entries come from their
companion models (trained without the layout that coincides with the swapped
configuration; ``companion = True``, marked with a dagger), the Standard rows' from the
models themselves (their single layout never shows the swap).  Block ``calvin`` (the
CALVIN analog on the multi-layout data, compute-matched): rows Standard (= the ECT-data
model: the multi-layout originals, independent sampling), Original data + ECT loss (=
the ECT data + ECT loss model: natural pairs), ECT data and ECT data + ECT loss with
constructed mirror counterparts; the same nuisance / unseen cells plus the training pool
(original and constructed demos, examples = timesteps) and the epochs over it
(``updates x batch size / examples``).

Counts pool every training seed and episode of a (model, cell): ``k`` successes of ``n``
with the two-sided ``1 - alpha`` Wilson interval (:func:`ectlab.stats.wilson`), which
covers rollout variability only (as the paper's intervals).  A model or cell without
records gives an empty entry.
"""
from __future__ import annotations

from typing import Mapping

import numpy as np
import pandas as pd

from ..stats import wilson
from .cells import CELL_LABELS, LAYOUT_CELLS

UR5E_ROWS = (   # (row label, model, companion model for Swap or None)
    ("Standard", "standard", None),
    ("Standard (B/4)", "standard_quarter", None),
    ("ECT data", "ect_data", "ect_data_companion"),
    ("ECT data + ECT loss", "ect_data_ect_loss", "ect_data_ect_loss_companion"),
)
CALVIN_ROWS = (
    ("Standard", "ect_data"),
    ("Original data + ECT loss", "ect_data_ect_loss"),
    ("ECT data", "constructed_ect_data"),
    ("ECT data + ECT loss", "constructed_ect_data_ect_loss"),
)
CALVIN_CELLS = tuple(c for c in LAYOUT_CELLS if c != "swap")
TABLE_COLUMNS = ("block", "row", "model", "cell", "companion", "k", "n", "rate", "lo", "hi",
                 "n_original_demos", "n_counterpart_demos", "n_examples", "updates", "epochs")
POOL_KEYS = ("n_original_demos", "n_counterpart_demos", "n_examples", "updates", "epochs")


def _entry(records: pd.DataFrame, model: str, cell: str, alpha: float) -> dict:
    g = records[(records["method"] == model) & (records["cell"] == cell)]
    if not len(g):
        return {"k": np.nan, "n": 0, "rate": np.nan, "lo": np.nan, "hi": np.nan}
    k, n = int(g["success"].astype(bool).sum()), int(len(g))
    p, lo, hi = wilson(k, n, alpha)
    return {"k": k, "n": n, "rate": round(p, 4), "lo": round(lo, 4), "hi": round(hi, 4)}


def layout_table(records: pd.DataFrame, pools: Mapping[str, dict] | None = None, alpha: float = 0.05) -> pd.DataFrame:
    """Long-form table (columns :data:`TABLE_COLUMNS`), one row per (block, row, cell).

    ``records``: rollout records with at least ``method`` (the model name), ``cell`` and
    ``success``; ``pools``: model -> :func:`ectlab.layout_study.pipeline.pool_summary`
    (the CALVIN block's pool columns; missing -> NaN)."""
    missing = {"method", "cell", "success"} - set(records.columns)
    if missing:
        raise ValueError(f"layout-study records lack columns {sorted(missing)}")
    pools = dict(pools or {})
    rows = []
    for label, model, companion in UR5E_ROWS:
        for cell in LAYOUT_CELLS:
            use = companion if (cell == "swap" and companion) else model
            rows.append({"block": "ur5e", "row": label, "model": use, "cell": cell,
                         "companion": bool(cell == "swap" and companion), **_entry(records, use, cell, alpha)})
    for label, model in CALVIN_ROWS:
        pool = {k: pools.get(model, {}).get(k, np.nan) for k in POOL_KEYS}
        for cell in CALVIN_CELLS:
            rows.append({"block": "calvin", "row": label, "model": model, "cell": cell, "companion": False,
                         **_entry(records, model, cell, alpha), **pool})
    df = pd.DataFrame(rows)
    for k in TABLE_COLUMNS:
        if k not in df:
            df[k] = np.nan
    return df[list(TABLE_COLUMNS)]


def _fmt(r) -> str:
    if not r.n:
        return "–"
    return f"{int(r.k)}/{int(r.n)} [{100 * r.lo:.0f}, {100 * r.hi:.0f}]" + ("†" if r.companion else "")


def _num(v, fmt: str = ".0f") -> str:
    if v is None or (isinstance(v, float) and not np.isfinite(v)):
        return "–"
    return format(float(v), fmt)


def layout_table_markdown(df: pd.DataFrame, alpha: float = 0.05) -> str:
    """The two blocks as Markdown: ``k/n [lo, hi]`` (Wilson, percent) per cell."""
    level = f"{100 * (1 - alpha):g}%"
    out = [f"**Fixed-budget layout study (UR5e analog).** k/n successes [Wilson {level}, percent]; "
           "† Swap by the companion model trained without the layout that coincides with the swapped "
           "configuration.", ""]
    cols = [CELL_LABELS[c] for c in LAYOUT_CELLS]
    out += ["| | " + " | ".join(cols) + " |", "|---" * (len(cols) + 1) + "|"]
    u = df[df.block == "ur5e"]
    for label, _, _ in UR5E_ROWS:
        g = u[u.row == label].set_index("cell")
        out.append(f"| {label} | " + " | ".join(_fmt(g.loc[c]) for c in LAYOUT_CELLS) + " |")
    out += ["", "**CALVIN analog (multi-layout data as the original data; compute-matched).** Pool: "
            "original + constructed demos, examples (timesteps); epochs = updates x batch / examples.", ""]
    cols = [CELL_LABELS[c] for c in CALVIN_CELLS] + ["demos (orig + constr.)", "examples", "epochs"]
    out += ["| | " + " | ".join(cols) + " |", "|---" * (len(cols) + 1) + "|"]
    c = df[df.block == "calvin"]
    for label, _ in CALVIN_ROWS:
        g = c[c.row == label].set_index("cell")
        first = g.iloc[0]
        pool = (f"{_num(first.n_original_demos)} + {_num(first.n_counterpart_demos)}", _num(first.n_examples),
                _num(first.epochs, ".3g"))
        out.append(f"| {label} | " + " | ".join(_fmt(g.loc[x]) for x in CALVIN_CELLS) + " | "
                   + " | ".join(pool) + " |")
    return "\n".join(out) + "\n"


def layout_table_latex(df: pd.DataFrame) -> str:
    """The top block as LaTeX rows in the paper's layout (``k/n``, dagger for companions)."""
    lines = [r"\begin{tabular}{@{}l cccccc@{}}", r"\toprule",
             r" & ID & Paraphrase & Attribute & Unseen pos. & Unseen obj.\,+\,pos. & Swap \\", r"\midrule"]
    u = df[df.block == "ur5e"]
    for label, _, _ in UR5E_ROWS:
        g = u[u.row == label].set_index("cell")
        cells = []
        for cell in LAYOUT_CELLS:
            r = g.loc[cell]
            cells.append("--" if not r.n else f"{int(r.k)}/{int(r.n)}" + (r"$^\dagger$" if r.companion else ""))
        lines.append(f"{label} & " + " & ".join(cells) + r" \\")
    lines += [r"\bottomrule", r"\end{tabular}"]
    return "\n".join(lines) + "\n"


# ----------------------------------------------------------------------------- figure
_COLOURS = {"can": "#cc1f1a", "jar": "#f2801a", "carton": "#d9d9d4", "cube": "#80389f"}


def _draw(ax, scene, title: str, training=None) -> None:
    from matplotlib.patches import Circle, Rectangle

    from ..sim import assets
    if training:
        for lay, pos in training.items():
            for name, (x, y) in pos.items():
                ax.plot(y, x, marker="x", color=_COLOURS.get(name, "#8b5a2b"), alpha=0.35, ms=5)
    for f in scene.fixtures:
        h = assets.FIXTURE_TYPES[f.type].footprint
        col = "white" if f.color == "white" else "#8b5a2b"
        ax.add_patch(Rectangle((f.pos[1] - h[1], f.pos[0] - h[0]), 2 * h[1], 2 * h[0], facecolor=col,
                               edgecolor="black", lw=1.0, alpha=0.8))
    for o in scene.objects:
        r = assets.OBJECT_TYPES[o.type].footprint
        col = "white" if (o.appearance is not None and o.appearance.color == "white") else _COLOURS[o.name]
        ax.add_patch(Circle((o.pos[1], o.pos[0]), r, facecolor=col, edgecolor="black", lw=0.8))
        ax.text(o.pos[1], o.pos[0] - r - 0.025, o.name, ha="center", va="top", fontsize=6)
    ax.plot(0.0, -0.40, marker="s", color="black", ms=6)
    ax.set_xlim(0.36, -0.36)        # y to the robot's left is drawn leftwards (the robot's view)
    ax.set_ylim(-0.44, 0.36)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])
    ax.set_title(title, fontsize=8)


def layout_figure(out_png: str, episodes_by_cell: Mapping[str, list] | None = None) -> None:
    """Top-down schematic (x away from the robot, drawn upwards; the robot base is the black
    square): the four training layouts at their nominal poses, then the first stored episode
    of every cell (training positions of every entity shown as faint crosses in the unseen
    cells)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..data.figures import save_figure
    from .family import LAYOUT_NAMES, nominal_positions, nominal_scene
    cells = [c for c in LAYOUT_CELLS if (episodes_by_cell or {}).get(c)]
    fig, axes = plt.subplots(2, max(4, len(cells)), figsize=(2.0 * max(4, len(cells)), 4.6), dpi=120)
    for ax in axes.ravel():
        ax.axis("off")
    for j, lay in enumerate(LAYOUT_NAMES):
        axes[0, j].axis("on")
        _draw(axes[0, j], nominal_scene(lay), f"training: {lay}")
    training = {lay: nominal_positions(lay) for lay in LAYOUT_NAMES}
    for j, cell in enumerate(cells):
        ep = episodes_by_cell[cell][0]
        axes[1, j].axis("on")
        _draw(axes[1, j], ep.scene, f"{CELL_LABELS[cell]}\n{ep.task}",
              training=training if cell in ("unseen_pos", "unseen_obj_pos") else None)
    fig.tight_layout()
    save_figure(fig, out_png)
    plt.close(fig)


def write_layout_table(record_files, policy_files, out_csv: str, out_md: str, out_tex: str,
                       alpha: float = 0.05) -> pd.DataFrame:
    """Read every model's records (``.../eval/<model>/seed<k>.parquet``) and checkpoints
    (``.../models/<model>/seed<k>/policy.pt``, the pool of the first seed of each model),
    build :func:`layout_table` and write CSV, Markdown and LaTeX."""
    import os
    from pathlib import Path

    from ..eval.rollout import read_records
    from .pipeline import pool_summary
    frames = [read_records(p) for p in record_files]
    records = (pd.concat(frames, ignore_index=True) if frames
               else pd.DataFrame(columns=["method", "cell", "success"]))
    pools: dict[str, dict] = {}
    for p in sorted(policy_files, key=lambda x: (Path(x).parent.parent.name, Path(x).parent.name)):
        pools.setdefault(Path(p).parent.parent.name, pool_summary(p))
    df = layout_table(records, pools, alpha)
    for path in (out_csv, out_md, out_tex):
        os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    df.to_csv(out_csv, index=False)
    Path(out_md).write_text(layout_table_markdown(df, alpha))
    Path(out_tex).write_text(layout_table_latex(df))
    return df
