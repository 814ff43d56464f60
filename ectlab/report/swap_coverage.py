"""The swap-coverage table (paper Table swap_coverage): how far the Swap cell's states lie
from the original and from the transformed (ECT counterpart) training layouts.
:func:`read_layouts` reads the layouts from the stored episode, demo and counterpart files,
:func:`swap_distances` measures them (:func:`layout_distance`), :func:`swap_coverage`
summarises per suite and :func:`make_swap_coverage` writes the table."""
from __future__ import annotations

import json
import math
import os
from typing import Mapping, Sequence

import numpy as np
import pandas as pd

from ..stats import fmt_pct
from .formatting import SUITE_LABEL, SUITE_ORDER, is_missing, in_order, round_floats, sort_rows, write_table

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
    for suite in in_order(distances["suite"], SUITE_ORDER) if len(distances) else []:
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
    return round_floats(pd.DataFrame(rows, columns=cols))


def swap_coverage_display(tidy: pd.DataFrame) -> pd.DataFrame:
    def cm(x):
        return "" if is_missing(x) else f"{float(x):.1f}"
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
    from ..io import as_str as _attr
    from ..io import demo_layout, episode_names, iter_demos, open_counterpart_file, open_demo_file, open_episode_file
    from ..io import scene_layout as _scene_layout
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
        round_floats(d).to_csv(distances_csv, index=False, lineterminator="\n")
    tidy = swap_coverage(d, id_quantile=id_quantile)
    write_table(tidy, swap_coverage_display(tidy), outputs["csv"], outputs["md"], outputs["tex"],
                caption=("Layout distances (cm) from Swap states to the nearest original and transformed (ECT) "
                         f"training layout of the same task; ID scale = {id_quantile:g}th percentile of "
                         "ID-to-original distances."),
                label="tab:swap_coverage")
    return tidy
