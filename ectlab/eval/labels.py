"""Automatic behaviour labels of rollouts.

Every label here is computed **automatically** from simulator predicates and recorded
trajectories; none is a human annotation (the paper's human labels, App. C, are a
separate analysis that these only approximate, cf. its Table goal_trajectory_nn).

* **Source completion**: the *source* task's predicates hold at the terminal state
  (``record["source_success"]``), whatever the cell asked for.
* **Nearest-demonstration (NN) task** and the trajectory features:
  :mod:`ectlab.eval.trajectories`.
* **Choice label** (from simulator events, what ``coarse_label`` is where the records carry
  them): :mod:`ectlab.eval.choice_labels`.
* **Coarse label** (:func:`coarse_label`), the rule, applied in order:

  1. ``correct``: the episode's goal predicates hold at the terminal state;
  2. ``collapse``: the nearest demonstration of the suite is farther than the threshold
     tau, the ``THRESHOLD_PERCENTILE`` (95th) percentile of all within-task pairwise
     demonstration distances of the suite (pooled over its tasks): no demonstrated task is
     within the spread of a task's own demonstrations;
  3. ``source_retrieval``: the nearest demonstration belongs to the source task;
  4. ``other_task_retrieval``: it belongs to another demonstrated task.
* **Swap-and-shift stress probe** (App. C.3): :mod:`ectlab.eval.stress`.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np

from .choice_labels import CHOICE_LABELS, record_choices
from .trajectories import METRICS, THRESHOLD_PERCENTILE, DemoBank, record_trajectory

#: The labels of :func:`label_records`' ``coarse_label``: the choice labels.
COARSE_LABELS = CHOICE_LABELS
TRAJ_LABELS = ("correct", "source_retrieval", "other_task_retrieval", "collapse")
CALIBRATION_MIN = 5     # successful id rollouts needed to calibrate tau on the model itself


def coarse_label(success: bool, nn_task: str, nn_dist: float, source_task: str, threshold: float) -> str:
    """The coarse label rule (module docstring): correct > collapse > source > other task."""
    if success:
        return "correct"
    if nn_dist > threshold:
        return "collapse"
    return "source_retrieval" if nn_task == source_task else "other_task_retrieval"


def has_choice_events(records) -> bool:
    """Whether rollout records carry the choice events (records written before them do not)."""
    cols = records.columns if hasattr(records, "columns") else (records[0].keys() if records else ())
    return {"first_grasp_step", "final_places", "scene_json"} <= set(cols)


def label_records(records, banks: dict[str, DemoBank] | DemoBank, metric: str = "euclid",
                  q: float = THRESHOLD_PERCENTILE, factor: float = 1.0, trained_tasks: Sequence[str] | None = None,
                  calibrate: bool = True):
    """Automatic labels for one model's rollout records (list of dicts or a DataFrame) -> DataFrame.

    Two labels per record:

    * ``choice_label`` (:func:`choice_label`, from simulator events; needs records with
      choice events, else None) with ``choice`` / ``requested_choice`` / ``source_choice`` and
      the three-way summary ``threeway``; ``trained_tasks`` are the other demonstrated tasks
      (default: every task of the suite);
    * ``traj_label_<m>`` for both metrics: the nearest-demonstration rule
      (:func:`coarse_label`) on the trajectory from the first policy action (settle steps
      dropped), with tau per metric calibrated on the same records' successful ``id``
      rollouts (the q-th percentile of their nearest-demonstration distances; at least
      ``CALIBRATION_MIN`` of them, ``calibrate``), else ``factor`` x the q-th percentile of the
      bank's within-task demonstration distances (``tau_source_<m>`` says which).

    ``coarse_label`` is the choice label when available, else ``traj_label_<metric>``
    (``label_source``). ``banks``: a DemoBank per suite (or one for all records).
    """
    import pandas as pd
    rows = records.to_dict("records") if hasattr(records, "to_dict") else list(records)
    events = has_choice_events(records) if rows else False
    out = []
    for r in rows:
        bank = banks if isinstance(banks, DemoBank) else banks[r["suite"]]
        tr = record_trajectory(r)
        row = {k: r.get(k) for k in ("arch", "method", "scale", "seed", "suite", "task", "cell", "episode")}
        row.update(success=bool(r["success"]), source_completion=bool(r["source_success"]))
        for m in METRICS:
            row[f"nn_task_{m}"], row[f"nn_dist_{m}"] = bank.nearest(tr, m)
        row["nn_is_source"] = row[f"nn_task_{metric}"] == r["task"]
        if events:
            row.update(record_choices(r, trained_tasks))
        else:
            row.update(choice=None, requested_choice=None, source_choice=None, choice_label=None, threeway=None)
        out.append(row)
    df = pd.DataFrame(out)
    if not len(df):
        return df
    for m in METRICS:
        tau, src = None, "demos"
        for suite, g in df.groupby("suite"):
            ok = g[(g.cell == "id") & g.success]
            if calibrate and len(ok) >= CALIBRATION_MIN:
                t, s_ = float(np.percentile(ok[f"nn_dist_{m}"], q)), "id_success"
            else:
                bank = banks if isinstance(banks, DemoBank) else banks[suite]
                t, s_ = factor * bank.threshold(m, q), "demos"
            df.loc[g.index, f"tau_{m}"] = t
            df.loc[g.index, f"tau_source_{m}"] = s_
        df[f"traj_label_{m}"] = [coarse_label(s_, t, d, task, tau_)
                                 for s_, t, d, task, tau_ in zip(df.success, df[f"nn_task_{m}"], df[f"nn_dist_{m}"],
                                                                 df.task, df[f"tau_{m}"])]
    df["threshold"] = df[f"tau_{metric}"]
    df["label_metric"] = metric
    df["label_source"] = "choice" if events else f"trajectory_{metric}"
    df["coarse_label"] = df["choice_label"] if events else df[f"traj_label_{metric}"]
    return df


def label_agreement(labels) -> "object":
    """Agreement of the trajectory labels with the choice labels on the failures a choice label
    calls a retrieval (paper Table goal_trajectory_nn): per suite x cell x metric, the number
    of such failures and the share whose trajectory label names the same kind of retrieval."""
    import pandas as pd
    from ..stats import wilson
    df = labels[labels.choice_label.isin(["source_retrieval", "other_task_retrieval"])]
    rows = []
    for (suite, cell), g in df.groupby(["suite", "cell"], sort=True):
        for m in METRICS:
            k, n = int((g[f"traj_label_{m}"] == g.choice_label).sum()), len(g)
            p, lo, hi = wilson(k, n)
            rows.append({"suite": suite, "cell": cell, "metric": m, "retrievals": n, "agree": k,
                         "share": round(p, 4), "lo": round(lo, 4), "hi": round(hi, 4)})
    return pd.DataFrame(rows, columns=["suite", "cell", "metric", "retrievals", "agree", "share", "lo", "hi"])


def label_share_rows(df, keys, column: str = "coarse_label", labels=COARSE_LABELS, name: str = "label",
                     combined=None, alpha: float = 0.05) -> list[dict]:
    """The one computation of label shares: per group of ``keys`` (first-appearance order)
    and label of ``labels`` (then each of ``combined``: {label: (labels it sums)}), the count
    ``k`` of rows whose ``column`` is that label, the group size ``n`` and the share with its
    two-sided ``1 - alpha`` Wilson interval (``share``, ``lo``, ``hi``, unrounded).  Rows are
    dicts ``{**keys, name: label, "k", "n", "share", "lo", "hi"}``."""
    from ..stats import wilson
    keys = list(keys)
    rows = []
    for k, g in df.groupby(keys, sort=False):
        n = len(g)
        counts = {lab: int((g[column] == lab).sum()) for lab in labels}
        for lab, parts in (combined or {}).items():
            counts[lab] = sum(counts[p] for p in parts)
        for lab, c in counts.items():
            p, lo, hi = wilson(c, n, alpha)
            rows.append({**dict(zip(keys, k if isinstance(k, tuple) else (k,))), name: lab, "k": c, "n": n,
                         "share": p, "lo": lo, "hi": hi})
    return rows
