"""How the paper tables look: the fixed row orders (:data:`SUITE_ORDER`, :data:`ARCH_ORDER`,
:data:`METHOD_ORDER`, :data:`LABEL_ORDER`, scale descending, :data:`ectlab.eval.cells.CELLS`)
and :func:`sort_rows`, the display labels, rounding to :data:`DECIMALS` places, the text of
rates, intervals and signed differences, and :func:`write_table` (CSV of the tidy numbers,
Markdown and booktabs LaTeX of the display table)."""
from __future__ import annotations

import math
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np
import pandas as pd

from ..eval.cells import CELLS
from ..eval.labels import COARSE_LABELS
from ..stats import fmt_ci, fmt_pct
from .table_writers import to_latex, to_markdown

SUITE_ORDER = ("spatial", "object", "goal", "long")
ARCH_ORDER = ("prefix", "cross", "replay")
METHOD_ORDER = ("standard", "ect_data", "ect_loss", "ect_obj_data", "ect_obj_loss", "original_ect_loss", "replay")
LABEL_ORDER = tuple(COARSE_LABELS) + ("retrieval_like",)
SUITE_LABEL = {"spatial": "Spatial", "object": "Object", "goal": "Goal", "long": "Long"}
ARCH_LABEL = {"prefix": "prefix", "cross": "cross", "replay": "-"}
METHOD_LABEL = {"standard": "Standard", "ect_data": "ECT data", "ect_loss": "ECT data + ECT loss",
                "original_ect_loss": "Original data + ECT loss",     # natural pairs (paper Sec. 5.3)
                # object-centric counterparts (ectlab.data.object_centric): fixtures stay, the named object moves
                "ect_obj_data": "ECT-obj data", "ect_obj_loss": "ECT-obj data + ECT loss",
                "replay": "Replay (nearest demo)"}   # the open-loop retriever reference (ectlab.eval.replay)
CELL_LABEL = {"id": "ID", "sem": "Sem.", "obj": "Obj.", "swap": "Swap", "task": "Task", "env": "Env."}
COARSE_LABEL_TEXT = {"correct": "Correct", "near_correct": "Near-correct", "source_retrieval": "Source retr.",
                     "other_task_retrieval": "Other-task retr.", "collapse": "Collapse",
                     "retrieval_like": "Retrieval-like"}
DECIMALS = 4              # rounding of every float in the CSV outputs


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


def in_order(values: Iterable, order: Sequence) -> list:
    """The distinct ``values``: those in ``order`` first, in that order, then the others by name."""
    vals = list(dict.fromkeys(values))
    return [v for v in order if v in vals] + sorted((v for v in vals if v not in order), key=str)


def round_floats(df: pd.DataFrame, decimals: int = DECIMALS) -> pd.DataFrame:
    """A copy of ``df`` with every float column rounded to ``decimals`` places."""
    out = df.copy()
    for c in out.columns:
        if pd.api.types.is_float_dtype(out[c]):
            out[c] = out[c].round(decimals)
    return out


def empty_frame(columns: Sequence[str]) -> pd.DataFrame:
    """An empty frame with ``columns`` (object dtype)."""
    return pd.DataFrame({c: pd.Series(dtype=object) for c in columns})


def rate_text(rate, lo=None, hi=None, sd=None) -> str:
    """``rate`` as a percentage, with `` ± sd`` and the interval ``[lo, hi]`` when given."""
    s = fmt_pct(rate)
    if s and sd is not None and not is_missing(sd):
        s += f" ± {fmt_pct(sd)}"
    if s and lo is not None and not is_missing(lo):
        s += f" {fmt_ci(lo, hi)}"
    return s


def is_missing(x) -> bool:
    """None or a non-finite float."""
    return x is None or (isinstance(x, (float, np.floating)) and not math.isfinite(float(x)))


def fmt_signed(x) -> str:
    """Percentage points with a sign: ``0.217 -> '+21.7'``, ``-0.003 -> '-0.3'``, 0 -> '0.0'."""
    s = fmt_pct(x)
    if not s or s == "0.0" or s.startswith("-"):
        return s
    return "+" + s


def fmt_signed_ci(lo, hi) -> str:
    if is_missing(lo) or is_missing(hi):
        return ""
    return f"[{fmt_signed(lo)}, {fmt_signed(hi)}]"


def delta_text(d, lo, hi) -> str:
    """A signed difference with its signed interval (:func:`fmt_signed`, :func:`fmt_signed_ci`)."""
    s = fmt_signed(d)
    ci = fmt_signed_ci(lo, hi)
    return f"{s} {ci}" if s and ci else s


def model_columns(df: pd.DataFrame) -> pd.DataFrame:
    """The display columns Suite, Arch, Method, Data of the model keys ``df`` has."""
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


def write_table(tidy: pd.DataFrame, display: pd.DataFrame, csv: str, md: str, tex: str,
                caption: str | None = None, label: str | None = None) -> None:
    """CSV of the tidy numbers; Markdown and booktabs LaTeX of the display table."""
    for p in (csv, md, tex):
        Path(p).parent.mkdir(parents=True, exist_ok=True)
    round_floats(tidy).to_csv(csv, index=False, lineterminator="\n")
    with open(md, "w", encoding="utf-8", newline="\n") as fh:
        fh.write(to_markdown(display, floatfmt=".1f"))
    with open(tex, "w", encoding="utf-8", newline="\n") as fh:
        fh.write(to_latex(display, floatfmt=".1f", caption=caption, label=label))
