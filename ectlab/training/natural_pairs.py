"""Natural pairs: ECT-loss pairs found among existing demonstrations (paper Sec. 5.3, App. CALVIN).

CALVIN's original data already hold the same instruction demonstrated in different
scenes that need different actions; the paper's "original data + ECT loss" trains on
those demonstrations only, pairing each with "a same-instruction demonstration from a
different scene" (no construction, no replay), aligned by a linear time warp when the
two are not frame-aligned (as for the hand-guided UR5e demos).  This module builds that
pair index from demo files (:func:`build_natural_pairs`), by the following rule.

**Candidates.**  Demos *a* and *b* are natural counterparts when

1. *same instruction*: their instruction texts are equal (exact string match of the demo
   attr ``instruction``, else the file's);
2. *not the same demo*: (real file path, demo name) differ;
3. *different layout*: their initial layouts differ in a goal-relevant entity:
   ``max_e ||xy_a(e) - xy_b(e)||_2 > min_displacement``.  Positions are the planar
   ``(x, y)`` of the demo attr ``layout`` (``{name: [x, y, yaw]}``, the initial scene,
   :func:`ectlab.tasks.spec.scene_to_dict`); the goal-relevant entities ``e`` are the
   objects and fixtures named by the demo's goal predicates (attr ``goals``, else the
   file's: ``on`` / ``in`` -> object and fixture, ``open`` -> the cabinet, ``at`` -> the
   object; regions are fixed and not entities), taken over both demos; a demo without
   goals counts every entity of its layout.  An entity missing from either layout is an
   error (the two demos do not describe the same task).  The default threshold
   :data:`DEFAULT_MIN_DISPLACEMENT` = 0.06 m exceeds ``2 * sqrt(2) * 0.02`` = 0.057 m, the
   largest planar offset two draws of the default placement noise (+-0.02 m per axis,
   ``demos.layout_noise``) can give one object, so two re-draws of one nominal layout are
   never "different layouts", while a mirrored or re-arranged layout (objects moved by
   10 cm or more) is.  The ectlab LIBERO-analog suites give every task its own
   instruction and a single noisy layout, so they hold no natural pairs by this rule
   (as LIBERO needed constructed counterparts); multi-layout data do.

**Pairing.**  Every demo is an *anchor* in input order (files as given, demos in natural
order) and gets ``min(partners_per_demo, #candidates)`` partners drawn uniformly without
replacement from its candidates (in the same input order) with one numpy PCG64 generator
seeded by ``derive_seed(seed, "natural_pairs")``; anchors without candidates get no row.
Each (anchor, partner) is one index row with the anchor as ``source`` and the partner as
``counterpart``, so (a, b) and (b, a) may both appear.  With one partner per demo every
paired demo is a source exactly once, and the ECT-loss sampler (which draws sources by
timestep, :class:`~ectlab.training.samplers.PairSampler`) sees the originals' marginal.

**Time warp.**  The partner's timestep is the anchor's mapped linearly by progress,
``t_b = round(t_a / (T_a - 1) * (T_b - 1))`` (:func:`linear_time_warp`, the sampler's
:func:`~ectlab.training.samplers.aligned_timestep`), so first frame maps to first frame,
last to last, and the map is monotone.  The index records both lengths and
``time_warp = "linear"``; the sampler checks the lengths against the loaded demos (a
stale index is an error) and accepts only the linear warp.

**Columns.**  The constructed pair index's (:data:`ectlab.data.counterparts.PAIR_COLUMNS`,
``transform = "natural"``) plus ``source_length``, ``counterpart_length`` (timesteps),
``displacement`` (m, the max goal-entity offset, rounded to 1e-6) and ``time_warp``
(:data:`NATURAL_PAIR_COLUMNS`).  File paths are written as given.
"""
from __future__ import annotations

import json
import math
import os
from collections import Counter
from dataclasses import dataclass
from typing import Sequence

import numpy as np
import pandas as pd

from ..io.atomic import atomic_path
from ..io import as_str as _s
from ..io import demo_names, demo_sort_key, open_demo_file
from ..seeding import derive_seed
from .dataset import path_key
from .samplers import PAIR_COLUMNS, aligned_timestep

NATURAL_TRANSFORM = "natural"
LINEAR_WARP = "linear"
DEFAULT_MIN_DISPLACEMENT = 0.06       # m; see the module docstring
NATURAL_PAIR_COLUMNS = PAIR_COLUMNS + ("source_length", "counterpart_length", "displacement", "time_warp")

#: The time warp of natural pairs: partner timestep(s) from anchor timestep(s) (arrays of equal shape).
linear_time_warp = aligned_timestep


@dataclass(frozen=True)
class DemoLayout:
    """What the pairing rule reads of one demo (no images)."""

    file: str                                   # the file path as given
    name: str                                   # demo group name, e.g. "demo_3"
    instruction: str
    suite: str
    task: str
    length: int                                 # timesteps T
    positions: dict[str, tuple[float, float]]   # entity -> initial planar (x, y), m
    goal_entities: tuple[str, ...]              # entities the goals name (all of ``positions`` without goals)


def goal_entities(goals: Sequence[Sequence]) -> tuple[str, ...]:
    """Objects / fixtures named by goal predicates (``on``/``in``: both, ``open``: the
    cabinet, ``at``: the object; the region of ``at`` is not an entity), sorted."""
    out: set[str] = set()
    for g in goals:
        if not g:
            raise ValueError(f"empty goal predicate in {list(goals)!r}")
        kind = str(g[0])
        if kind in ("on", "in"):
            out.update((str(g[1]), str(g[2])))
        elif kind in ("open", "at"):
            out.add(str(g[1]))
        else:
            raise ValueError(f"unknown goal predicate kind {kind!r} in {list(goals)!r}")
    return tuple(sorted(out))


def read_demo_layouts(files: Sequence[str | os.PathLike],
                      demos: Sequence[Sequence[str] | None] | None = None) -> list[DemoLayout]:
    """The :class:`DemoLayout` of every selected demo, files in the given order, demos in
    natural order.  ``demos`` (aligned with ``files``; entry None = all) selects names.
    A missing / corrupt file or a demo without a readable ``layout`` raises, naming both."""
    files = [os.fspath(f) for f in files]
    if demos is not None and len(demos) != len(files):
        raise ValueError(f"demos has {len(demos)} entries for {len(files)} files")
    out: list[DemoLayout] = []
    for i, path in enumerate(files):
        with open_demo_file(path) as f:
            avail = demo_names(f)
            want = avail if demos is None or demos[i] is None else sorted(demos[i], key=demo_sort_key)
            missing = [n for n in want if n not in f["data"]]
            if missing:
                raise KeyError(f"{path}: demos not found: {missing[:5]}")
            file_goals = f.attrs.get("goals")
            for n in want:
                g = f["data"][n]
                T = int(g.attrs["num_samples"]) if "num_samples" in g.attrs else int(g["actions"].shape[0])
                if T < 1:
                    continue
                if "layout" not in g.attrs:
                    raise ValueError(f"{path}/{n}: no 'layout' attr (initial scene positions), "
                                     f"cannot tell its layout apart")
                try:
                    lay = json.loads(_s(g.attrs["layout"]))
                    pos = {str(k): (float(v[0]), float(v[1])) for k, v in lay.items()}
                except (ValueError, TypeError, IndexError, AttributeError) as e:
                    raise ValueError(f"{path}/{n}: malformed 'layout' attr ({type(e).__name__}: {e})") from e
                raw = g.attrs.get("goals", file_goals)
                try:
                    ents = goal_entities(json.loads(_s(raw))) if raw is not None else tuple(sorted(pos))
                except ValueError as e:
                    raise ValueError(f"{path}/{n}: bad 'goals' attr: {e}") from e
                instr = _s(g.attrs.get("instruction", f.attrs.get("instruction", "")))
                out.append(DemoLayout(path, n, instr, _s(g.attrs.get("suite", f.attrs.get("suite", ""))),
                                      _s(g.attrs.get("task", f.attrs.get("task", ""))), T, pos, ents))
    return out


def layout_displacement(a: DemoLayout, b: DemoLayout) -> float:
    """Largest planar distance (m) between the initial positions of any entity that the
    goals of ``a`` or ``b`` name; raises when one of them lacks such an entity."""
    ents = sorted(set(a.goal_entities) | set(b.goal_entities))
    if not ents:
        raise ValueError(f"{a.file}/{a.name} and {b.file}/{b.name}: no goal-relevant entity to compare")
    d = 0.0
    for e in ents:
        for x in (a, b):
            if e not in x.positions:
                raise ValueError(f"{x.file}/{x.name}: layout has no {e!r} (named by the goals of a "
                                 f"same-instruction demo); has {sorted(x.positions)}")
        (xa, ya), (xb, yb) = a.positions[e], b.positions[e]
        d = max(d, math.hypot(xa - xb, ya - yb))
    return d


def build_natural_pairs(files: Sequence[str | os.PathLike], demos: Sequence[Sequence[str] | None] | None = None,
                        *, seed: int, min_displacement: float = DEFAULT_MIN_DISPLACEMENT,
                        partners_per_demo: int = 1) -> pd.DataFrame:
    """The natural pair index of the selected demos (rule: module docstring), one row per
    (anchor, partner), columns :data:`NATURAL_PAIR_COLUMNS`; an empty frame (same columns)
    when no demo has a candidate.  Same inputs and seed give the same frame."""
    if not min_displacement >= 0.0 or not math.isfinite(min_displacement):
        raise ValueError(f"min_displacement must be a finite value >= 0, got {min_displacement}")
    if int(partners_per_demo) < 1:
        raise ValueError(f"partners_per_demo must be >= 1, got {partners_per_demo}")
    lays = read_demo_layouts(files, demos)
    keys = [(path_key(x.file), x.name) for x in lays]
    dup = sorted(k for k, n in Counter(keys).items() if n > 1)
    if dup:
        raise ValueError(f"demos selected more than once: {dup[:3]}")
    groups: dict[str, list[int]] = {}
    for i, x in enumerate(lays):
        groups.setdefault(x.instruction, []).append(i)
    rng = np.random.Generator(np.random.PCG64(derive_seed(seed, "natural_pairs")))
    rows = []
    for i, a in enumerate(lays):
        cands, disp = [], []
        for j in groups[a.instruction]:
            if j == i:
                continue
            d = layout_displacement(a, lays[j])
            if d > min_displacement:
                cands.append(j)
                disp.append(d)
        if not cands:
            continue
        k = min(int(partners_per_demo), len(cands))
        for c in rng.choice(len(cands), size=k, replace=False):
            b = lays[cands[int(c)]]
            rows.append({"suite": a.suite, "task": a.task, "instruction": a.instruction,
                         "source_file": a.file, "source_demo": a.name,
                         "counterpart_file": b.file, "counterpart_demo": b.name,
                         "transform": NATURAL_TRANSFORM, "source_length": a.length, "counterpart_length": b.length,
                         "displacement": round(float(disp[int(c)]), 6), "time_warp": LINEAR_WARP})
    return pd.DataFrame(rows, columns=list(NATURAL_PAIR_COLUMNS))


def write_natural_pairs(demo_paths: Sequence[str], subsets_json: str, out_csv: str, *, scale: int, seed: int,
                        min_displacement: float = DEFAULT_MIN_DISPLACEMENT,
                        partners_per_demo: int = 1) -> pd.DataFrame:
    """The workflow's natural pair index: pairs among the ``scale`` % training pool of
    ``subsets_json`` (:func:`ectlab.training.subsets.write_subsets`; held-out demos are
    never in it), written to ``out_csv``."""
    with open(subsets_json) as fh:
        sub = json.load(fh)
    if str(scale) not in sub:
        raise ValueError(f"{subsets_json} has no subset for scale {scale}% (has {sorted(sub)})")
    chosen = sub[str(scale)]
    missing = [p for p in demo_paths if p not in chosen]
    if missing:
        raise ValueError(f"{subsets_json} does not list demo file(s) {missing}")
    df = build_natural_pairs(list(demo_paths), [chosen[p] for p in demo_paths], seed=seed,
                             min_displacement=min_displacement, partners_per_demo=partners_per_demo)
    os.makedirs(os.path.dirname(os.path.abspath(out_csv)), exist_ok=True)
    with atomic_path(out_csv) as tmp:
        df.to_csv(tmp, index=False)
    return df
