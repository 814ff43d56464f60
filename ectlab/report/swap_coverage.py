"""The swap-coverage tables (paper Table swap_coverage): how far the Swap cell's states lie
from the original and from the transformed (ECT counterpart) training layouts, and whether
a model's Swap success falls with that distance.

:func:`read_layouts` reads the layouts (and how every entity looks) from the stored episode,
demo and counterpart files, :func:`swap_distances` measures them (:func:`layout_distance`),
:func:`swap_coverage` summarises per suite, :func:`swap_coverage_episodes` puts every
episode's distances beside each model's success on it, and :func:`make_swap_coverage`
writes both tables.

Matching.  Two scenes are compared entity by entity, and *which* entity of one scene
stands for which of the other decides the number.  By name, Spatial's two identical bowls
(``bowl_a``, ``bowl_b``) exchanged are far from the training layout although the camera
sees the same scene; the policy cannot tell them apart either.  So entities that look the
same (same kind, type and appearance, :func:`entity_looks`) are matched in the best
permutation, the one of minimum total distance (:func:`match_layouts`); entities that look
different are matched by name as before."""
from __future__ import annotations

import json
import math
import os
from typing import Mapping, Sequence

import numpy as np
import pandas as pd

from ..stats import fmt_pct
from .formatting import (ARCH_LABEL, METHOD_LABEL, SUITE_LABEL, SUITE_ORDER, is_missing, in_order, round_floats,
                         sort_rows, write_table)


def entity_looks(scene_json: str | bytes | None) -> dict[str, str] | None:
    """Entity -> a key of how it looks, from a stored scene's JSON
    (:meth:`ectlab.sim.scene.Scene.to_json`): ``fixture:<type>:<colour>`` or
    ``object:<type>:<colour>:<scale>:<texture>`` (an object without an appearance has its
    type's default look).  Two entities with the same key cannot be told apart in an image;
    None without a scene."""
    if scene_json is None:
        return None
    from ..sim.assets import OBJECT_TYPES
    d = json.loads(scene_json.decode() if isinstance(scene_json, bytes) else scene_json)
    out = {}
    for f in d.get("fixtures", ()):
        out[f["name"]] = f"fixture:{f['type']}:{f.get('color') or 'default'}"
    for o in d.get("objects", ()):
        ap = o.get("appearance")
        if not ap and o["type"] in OBJECT_TYPES:
            dflt = OBJECT_TYPES[o["type"]].default
            ap = {"color": dflt.color, "scale": dflt.scale, "texture": dflt.texture}
        look = "default" if not ap else f"{ap['color']}:{float(ap['scale']):g}:{ap['texture']}"
        out[o["name"]] = f"object:{o['type']}:{look}"
    return out


def _xy(layout, name) -> np.ndarray:
    return np.array([float(layout[name][0]), float(layout[name][1])])


def match_layouts(a: Mapping[str, Sequence[float]], b: Mapping[str, Sequence[float]],
                  looks: Mapping[str, str] | None = None, looks_b: Mapping[str, str] | None = None,
                  only: Sequence[str] | None = None) -> tuple[float, bool]:
    """Mean planar (x, y) distance in metres between the entities of layout ``a``
    (``{name: [x, y, ...]}``; only the names in ``only`` when given) and their matches in
    ``b``, and whether the matching pairs any entity with one of another name.

    Without ``looks`` an entity matches the entity of the same name (names ``b`` lacks
    are left out).  With ``looks`` (entity -> look key of ``a``, :func:`entity_looks`;
    ``looks_b`` those of ``b``, default the same) an entity of ``a`` may match any entity of
    ``b`` that looks the same, one to one, in the assignment of minimum total distance
    (``scipy.optimize.linear_sum_assignment``); an entity without a look key matches by
    name.  NaN when nothing matches."""
    names = [n for n in a if only is None or n in set(only)]
    if looks is None:
        pairs = [(n, n) for n in names if n in b]
        if not pairs:
            return math.nan, False
        return float(np.mean([np.linalg.norm(_xy(a, x) - _xy(b, y)) for x, y in pairs])), False
    from scipy.optimize import linear_sum_assignment
    lb = looks if looks_b is None else looks_b
    groups: dict = {}
    for n in names:
        groups.setdefault(looks.get(n, ("name", n)), []).append(n)
    total, count, permuted = 0.0, 0, False
    for key, rows in groups.items():
        cols = ([m for m in b if lb.get(m, looks.get(m, ("name", m))) == key]
                if not (isinstance(key, tuple) and key[0] == "name") else [m for m in rows if m in b])
        if not cols:
            continue
        cost = np.array([[np.linalg.norm(_xy(a, x) - _xy(b, y)) for y in cols] for x in rows])
        r, c = linear_sum_assignment(cost)
        total += float(cost[r, c].sum())
        count += len(r)
        permuted |= any(rows[i] != cols[j] for i, j in zip(r, c))
    return (total / count, permuted) if count else (math.nan, False)


def layout_distance(a: Mapping[str, Sequence[float]], b: Mapping[str, Sequence[float]],
                    looks: Mapping[str, str] | None = None, looks_b: Mapping[str, str] | None = None,
                    only: Sequence[str] | None = None) -> float:
    """The distance of :func:`match_layouts`: by name without ``looks``, look-alikes in the
    best permutation with them."""
    return match_layouts(a, b, looks, looks_b, only)[0]


def _nearest(layout, bank: list, looks=None, bank_looks: list | None = None, only=None) -> tuple[float, bool]:
    """The distance to the nearest layout of ``bank`` and whether its matching permutes names."""
    best, perm = math.nan, False
    for i, other in enumerate(bank):
        lb = bank_looks[i] if bank_looks is not None else None
        d, p = match_layouts(layout, other, looks, lb if lb is not None else looks, only)
        if not math.isnan(d) and (math.isnan(best) or d < best):
            best, perm = d, p
    return best, perm


def _value(r, col):
    v = getattr(r, col, None)
    return None if v is None or (isinstance(v, float) and math.isnan(v)) else v


DISTANCE_COLUMNS = ["suite", "task", "cell", "episode", "to_original", "to_transformed", "permuted",
                    "exchanged", "exchanged_to_original", "exchanged_to_transformed", "by_name_to_original",
                    "by_name_to_transformed"]


def swap_distances(swap: pd.DataFrame, originals: pd.DataFrame, transformed: pd.DataFrame,
                   ident: pd.DataFrame | None = None, matching: str = "permutation") -> pd.DataFrame:
    """Per evaluation episode: the layout distance (m) to the nearest original training
    layout and to the nearest transformed (ECT counterpart) training layout of the same
    suite and task.

    Every input has columns suite, task, layout (``{name: [x, y, yaw]}``) and optionally
    ``looks`` (:func:`entity_looks`); ``swap`` and ``ident`` (the ID episodes, the reference
    scale) also ``episode`` and optionally ``swapped`` (the two entities the Swap
    exchanged), ``transformed`` optionally ``transform`` (the construction that made the
    counterpart).  With ``matching="permutation"`` and looks, look-alikes are matched in
    the best permutation (:func:`match_layouts`), else by name.

    Returns :data:`DISTANCE_COLUMNS` and one ``cp_<construction>`` column per construction
    the counterparts name (read from the data, sorted): ``to_*`` the nearest distance,
    ``permuted`` whether the nearest counterpart is matched with look-alikes exchanged,
    ``exchanged_to_*`` the nearest distance over the exchanged entities alone (each bank
    layout's own best match; NaN for an episode that exchanged nothing), ``by_name_to_*``
    the by-name distances for comparison."""
    if matching not in ("permutation", "name"):
        raise ValueError(f"matching must be 'permutation' or 'name', got {matching!r}")

    def bank(frame):
        if frame is None or not len(frame):
            return {}
        out = {}
        for k, g in frame.groupby(["suite", "task"], sort=False):
            out[k] = {"layout": list(g["layout"]),
                      "looks": list(g["looks"]) if "looks" in g else None,
                      "transform": list(g["transform"]) if "transform" in g else None}
        return out
    banks_o, banks_t = bank(originals), bank(transformed)
    constructions = (sorted({str(t) for t in transformed["transform"].dropna()})
                     if len(transformed) and "transform" in transformed else [])
    empty = {"layout": [], "looks": None, "transform": None}
    rows = []
    for cell, frame in (("swap", swap), ("id", ident)):
        if frame is None:
            continue
        for r in frame.itertuples(index=False):
            key = (r.suite, r.task)
            bo, bt = banks_o.get(key, empty), banks_t.get(key, empty)
            looks = _value(r, "looks") if matching == "permutation" else None
            swapped = _value(r, "swapped")
            swapped = list(swapped) if swapped is not None and len(swapped) else None

            def near(b, only=None, by_name=False, which=None):
                lay, lk = b["layout"], b["looks"]
                if which is not None:
                    keep = [i for i, t in enumerate(b["transform"] or []) if str(t) == which]
                    lay, lk = [lay[i] for i in keep], (None if lk is None else [lk[i] for i in keep])
                if by_name or looks is None:
                    return _nearest(r.layout, lay, None, None, only)
                return _nearest(r.layout, lay, looks, lk, only)
            to_o, _ = near(bo)
            to_t, perm = near(bt)
            row = {"suite": r.suite, "task": r.task, "cell": cell, "episode": int(r.episode),
                   "to_original": to_o, "to_transformed": to_t, "permuted": bool(perm),
                   "exchanged": "" if swapped is None else "+".join(str(x) for x in swapped),
                   "exchanged_to_original": near(bo, swapped)[0] if swapped else math.nan,
                   "exchanged_to_transformed": near(bt, swapped)[0] if swapped else math.nan,
                   "by_name_to_original": near(bo, by_name=True)[0],
                   "by_name_to_transformed": near(bt, by_name=True)[0]}
            for c in constructions:
                row[f"cp_{c}"] = near(bt, which=c)[0] if bt["transform"] is not None else math.nan
            rows.append(row)
    cols = DISTANCE_COLUMNS + [f"cp_{c}" for c in constructions]
    out = pd.DataFrame(rows, columns=cols)
    if len(out):
        out["permuted"] = out["permuted"].astype(bool)
    return sort_rows(out, ["suite", "task", "cell", "episode"])


def swap_coverage(distances: pd.DataFrame, id_quantile: float = 90.0) -> pd.DataFrame:
    """Per suite (paper Table swap_coverage; distances in cm, as :func:`swap_distances`
    measured them, look-alikes matched in the best permutation): the ID scale (the
    ``id_quantile``-th percentile of ID-to-original distances), the median distance of the
    Swap states to the original and to the transformed layouts, the minimum distance to the
    transformed layouts, and the fraction of Swap states within the ID scale of each set.
    Beside them, for comparison: the median by-name distance to the transformed layouts,
    the median over the exchanged entities alone, and the share of Swap states whose nearest
    counterpart is matched with look-alikes exchanged (``permuted_share``)."""
    cols = ["suite", "n_swap", "n_tasks", "id_scale_cm", "median_to_original_cm", "median_to_transformed_cm",
            "min_to_original_cm", "min_to_transformed_cm", "within_id_scale_original",
            "within_id_scale_transformed", "median_by_name_to_transformed_cm", "median_exchanged_to_transformed_cm",
            "permuted_share"]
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

        def col(name):
            return sw[name].dropna() if name in sw else pd.Series(dtype=float)
        perm = sw.loc[sw["to_transformed"].notna(), "permuted"] if "permuted" in sw else pd.Series(dtype=bool)
        rows.append({"suite": suite, "n_swap": len(sw), "n_tasks": int(sw["task"].nunique()),
                     "id_scale_cm": 100.0 * scale if not math.isnan(scale) else math.nan,
                     "median_to_original_cm": cm(o, np.median), "median_to_transformed_cm": cm(t, np.median),
                     "min_to_original_cm": cm(o, np.min), "min_to_transformed_cm": cm(t, np.min),
                     "within_id_scale_original": within(o), "within_id_scale_transformed": within(t),
                     "median_by_name_to_transformed_cm": cm(col("by_name_to_transformed"), np.median),
                     "median_exchanged_to_transformed_cm": cm(col("exchanged_to_transformed"), np.median),
                     "permuted_share": float(perm.astype(bool).mean()) if len(perm) else math.nan})
    return round_floats(pd.DataFrame(rows, columns=cols))


def _cm(x) -> str:
    return "" if is_missing(x) else f"{100.0 * float(x):.1f}"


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
        "Median to transformed, by name (cm)": tidy["median_by_name_to_transformed_cm"].map(cm),
        "Median to transformed, exchanged only (cm)": tidy["median_exchanged_to_transformed_cm"].map(cm),
        "Nearest matched permuted (%)": tidy["permuted_share"].map(fmt_pct),
    })


def _model_id(arch, method, scale) -> str:
    return f"{arch}_{method}_{int(scale)}"


def swap_coverage_episodes(distances: pd.DataFrame, records: pd.DataFrame | None = None,
                           cells: Sequence[str] = ("swap",)) -> pd.DataFrame:
    """One row per evaluation episode of ``cells`` (the Swap cell): the distances of
    :func:`swap_distances` (to the nearest original, the nearest counterpart of each
    construction ``cp_<construction>``, the nearest counterpart overall, the exchanged
    entities alone, the permuted-match flag, by name) and, per model ``(arch, method,
    scale)`` of ``records`` (the evaluation records; the replay reference included),
    ``k_<arch>_<method>_<scale>`` = its successes on that stored episode over its training
    seeds and ``n_<arch>_<method>_<scale>`` its rollouts.  Sorted by the distance to the
    nearest counterpart within each suite, so a gain that falls with that distance shows
    down the table."""
    d = distances[distances["cell"].isin(list(cells))].copy() if len(distances) else distances.copy()
    if records is not None and len(records) and len(d):
        from .records import prepare_records
        rec = prepare_records(records)
        rec = rec[rec["cell"].isin(list(cells))]
        from .records import model_keys
        keys = ["suite", "task", "cell", "episode"]
        for arch, method, scale in model_keys(rec):
            m = rec[(rec["arch"] == arch) & (rec["method"] == method) & (rec["scale"] == scale)]
            c = m.groupby(keys, sort=False)["success"].agg(["sum", "size"]).reset_index()
            mid = _model_id(arch, method, scale)
            c = c.rename(columns={"sum": f"k_{mid}", "size": f"n_{mid}"})
            d = d.merge(c, on=keys, how="left", validate="one_to_one")
            for col in (f"k_{mid}", f"n_{mid}"):
                d[col] = d[col].astype("Int64")
    if not len(d):
        return round_floats(d.reset_index(drop=True))
    d = d.assign(_suite=d["suite"].map(lambda s: SUITE_ORDER.index(s) if s in SUITE_ORDER else len(SUITE_ORDER)))
    d = d.sort_values(["_suite", "suite", "to_transformed", "task", "episode"], kind="mergesort", na_position="last")
    return round_floats(d.drop(columns=["_suite"]).reset_index(drop=True))


def swap_coverage_episodes_display(tidy: pd.DataFrame) -> pd.DataFrame:
    """Distances in cm, the permuted flag, and each model's successes as ``k/n``."""
    out = pd.DataFrame({
        "Suite": tidy["suite"].map(lambda s: SUITE_LABEL.get(s, s)) if len(tidy) else [],
        "Task": tidy["task"] if len(tidy) else [],
        "Ep.": tidy["episode"].astype("int64") if len(tidy) else [],
        "Exchanged": tidy["exchanged"] if len(tidy) else [],
    })
    if not len(tidy):
        return out
    out["To original (cm)"] = tidy["to_original"].map(_cm)
    for c in [c for c in tidy.columns if c.startswith("cp_")]:
        out[f"To {c[3:]} (cm)"] = tidy[c].map(_cm)
    out["To transformed (cm)"] = tidy["to_transformed"].map(_cm)
    out["Permuted"] = tidy["permuted"].map(lambda x: "yes" if bool(x) else "")
    out["Exchanged only (cm)"] = tidy["exchanged_to_transformed"].map(_cm)
    out["By name (cm)"] = tidy["by_name_to_transformed"].map(_cm)
    for c in [c for c in tidy.columns if c.startswith("k_")]:
        mid = c[2:]
        arch, rest = mid.split("_", 1)
        method, scale = rest.rsplit("_", 1)
        label = f"{ARCH_LABEL.get(arch, arch)} {METHOD_LABEL.get(method, method)}" + (
            "" if scale == "100" else f" {scale}%")
        out[label.strip()] = [("" if pd.isna(k) else f"{int(k)}/{int(n)}")
                              for k, n in zip(tidy[c], tidy[f"n_{mid}"])]
    return out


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
      (and, with ``pair_index``, that the pair index lists), with its ``transform`` (the
      construction's name, ``"transformed"`` for a file without it).

    Every frame also has ``looks`` (:func:`entity_looks` of the stored ``scene``; None where
    a file stores no scene), the episodes ``swapped`` (the entities the Swap exchanged, from
    the episode's ``info``; None for other cells).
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
                info = json.loads(_attr(g.attrs["info"])) if "info" in g.attrs else {}
                scene = _attr(g.attrs["scene"])
                eps.append({"suite": _attr(g.attrs["suite"]), "task": _attr(g.attrs["task"]),
                            "cell": _attr(g.attrs["cell"]), "episode": int(g.attrs["episode"]),
                            "layout": _scene_layout(scene), "looks": entity_looks(scene),
                            "swapped": info.get("swapped")})
    for p in sorted({_norm(p) for p in demo_files}):
        keep = None if pool is None else pool.get(p, pool.get(os.path.basename(p)))
        with open_demo_file(p) as f:
            suite, task = _attr(f.attrs["suite"]), _attr(f.attrs["task"])
            for name, g in iter_demos(f):
                if keep is not None and name not in keep:
                    continue
                orig.append({"suite": suite, "task": task, "demo": name, "layout": demo_layout(g),
                             "looks": _looks_attr(g)})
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
                trans.append({"suite": suite, "task": task, "demo": name, "layout": demo_layout(g),
                              "looks": _looks_attr(g),
                              "transform": _attr(g.attrs["transform"]) if "transform" in g.attrs else "transformed"})
    return {"episodes": pd.DataFrame(eps, columns=["suite", "task", "cell", "episode", "layout", "looks", "swapped"]),
            "originals": pd.DataFrame(orig, columns=["suite", "task", "demo", "layout", "looks"]),
            "transformed": pd.DataFrame(trans, columns=["suite", "task", "demo", "layout", "looks", "transform"])}


def _looks_attr(g) -> dict | None:
    """:func:`entity_looks` of a demo / counterpart group's stored ``scene`` (None without one)."""
    from ..io import as_str
    return entity_looks(as_str(g.attrs["scene"])) if "scene" in g.attrs else None


def make_swap_coverage(*, outputs: Mapping[str, str], episode_files: Sequence, demo_files: Sequence,
                       counterpart_files: Sequence = (), subsets: str | None = None, pair_index: str | None = None,
                       scale: int = 100, id_quantile: float = 90.0, distances_csv: str | None = None,
                       episodes_outputs: Mapping[str, str] | None = None, records: Sequence = ()) -> pd.DataFrame:
    """Read the layouts (:func:`read_layouts`), write the swap-coverage table and, with
    ``episodes_outputs`` (csv, md, tex; or ``distances_csv`` for the CSV alone), the
    per-episode table :func:`swap_coverage_episodes` with the success of every model of the
    evaluation-record files ``records``."""
    lay = read_layouts(episode_files=episode_files, demo_files=demo_files, counterpart_files=counterpart_files,
                       subsets=subsets, scale=scale, pair_index=pair_index)
    eps = lay["episodes"]
    d = swap_distances(eps[eps["cell"] == "swap"], lay["originals"], lay["transformed"], eps[eps["cell"] == "id"])
    matching = ("identical-looking objects and fixtures (same type and appearance) matched in the best "
                "permutation, the others by name")
    if episodes_outputs or distances_csv:
        from .records import TABLE_COLUMNS, read_records
        rec = read_records(records, TABLE_COLUMNS) if records else None
        per = swap_coverage_episodes(d, rec)
        if episodes_outputs:
            write_table(per, swap_coverage_episodes_display(per), episodes_outputs["csv"], episodes_outputs["md"],
                        episodes_outputs["tex"],
                        caption=("Every Swap episode: layout distance (cm) to the nearest original and to the nearest "
                                 "counterpart of each construction of the same task (" + matching + "; exchanged "
                                 "only: over the two exchanged entities; by name: every entity by name), whether the "
                                 "nearest counterpart is matched with look-alikes exchanged, and each model's "
                                 "successes on the episode over its training seeds."),
                        label="tab:swap_coverage_episodes")
        if distances_csv:
            round_floats(per).to_csv(distances_csv, index=False, lineterminator="\n")
    tidy = swap_coverage(d, id_quantile=id_quantile)
    write_table(tidy, swap_coverage_display(tidy), outputs["csv"], outputs["md"], outputs["tex"],
                caption=("Layout distances (cm) from Swap states to the nearest original and transformed (ECT) "
                         "training layout of the same task, " + matching + f"; ID scale = {id_quantile:g}th "
                         "percentile of ID-to-original distances; by name: every entity matched by name; exchanged "
                         "only: over the two exchanged entities."),
                label="tab:swap_coverage")
    return tidy
