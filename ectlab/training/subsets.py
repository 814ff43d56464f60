"""Nested, seeded per-task demo subsets for the data-scale sweep (paper App. G.3)."""
from __future__ import annotations

import math
import os
from typing import Mapping, Sequence

import numpy as np

from ..io import demo_sort_key
from ..seeding import derive_seed


def nested_subsets(demo_names_by_task: Mapping[str, Sequence[str]], fractions: Sequence[float] = (0.25, 0.5, 1.0),
                   seed: int = 0) -> dict[float, dict[str, list[str]]]:
    """Per-task subsets with ``fraction -> {task: [demo names]}``, nested across fractions.

    Each task's names are put in a fixed order (natural sort), permuted with a generator
    seeded by ``derive_seed(seed, "subsets", task)``, and the first
    ``max(1, floor(f * n + 0.5))`` names of that one permutation form the fraction-f subset
    (returned in natural order).  A smaller fraction is therefore always a subset of a
    larger one, and the result depends only on (names, fractions, seed) -- not on dict
    order or on which other tasks are present.
    """
    fr = [float(f) for f in fractions]
    if any(not 0.0 < f <= 1.0 for f in fr):
        raise ValueError(f"fractions must lie in (0, 1], got {fr}")
    out: dict[float, dict[str, list[str]]] = {f: {} for f in fr}
    for task in sorted(demo_names_by_task):
        names = sorted(set(demo_names_by_task[task]), key=_natural)
        if not names:
            for f in fr:
                out[f][task] = []
            continue
        rng = np.random.Generator(np.random.PCG64(derive_seed(seed, "subsets", task)))
        perm = [names[i] for i in rng.permutation(len(names))]
        rank = {n: i for i, n in enumerate(names)}
        for f in fr:
            k = max(1, int(math.floor(f * len(names) + 0.5)))
            out[f][task] = sorted(perm[:k], key=rank.__getitem__)
    return out


_natural = demo_sort_key      # natural order of demo names (ectlab.io)


HELDOUT_KEY = "heldout"


def heldout_split(names: Sequence[str], n_heldout: int, seed: int, key: str) -> tuple[list[str], list[str]]:
    """(train names, held-out names) of one demo file: the first ``n_heldout`` names of a
    permutation seeded by ``derive_seed(seed, "heldout", key)``; both in natural order.
    ``n_heldout`` must leave at least one training demo."""
    names = sorted(set(names), key=_natural)
    if n_heldout < 0 or (n_heldout and n_heldout >= len(names)):
        raise ValueError(f"{key}: cannot hold out {n_heldout} of {len(names)} demos (at least one must be trained on)")
    rng = np.random.Generator(np.random.PCG64(derive_seed(seed, "heldout", key)))
    perm = [names[i] for i in rng.permutation(len(names))]
    held = set(perm[:n_heldout])
    return [n for n in names if n not in held], [n for n in names if n in held]


def write_subsets(demo_paths: Sequence[str], out_json: str, scales: Sequence[int], demos_per_task: int | None,
                  seed: int, heldout_per_task: int = 0) -> dict[str, dict[str, list[str]]]:
    """Write ``{scale: {demo file: [demo names]}, "heldout": {demo file: [demo names]}}``.

    First ``heldout_per_task`` demos of every file are set aside (:func:`heldout_split`,
    keyed by the file's basename so the split does not depend on the directory): the
    validation split, never trained on at any scale.  The 100% pool of a task is
    ``demos_per_task`` of the remaining demos (all when None); a scale of s percent keeps
    ``s / 100`` of that pool.  All subsets of a task come from one seeded permutation, so
    25% is inside 50% is inside 100%.
    """
    import json

    from ..io import demo_names, open_demo_file
    names_by_file: dict[str, list[str]] = {}
    heldout: dict[str, list[str]] = {}
    for p in demo_paths:
        with open_demo_file(p) as f:
            names = demo_names(f)
        train, held = heldout_split(names, int(heldout_per_task), seed, os.path.basename(str(p)))
        names_by_file[str(p)] = train
        heldout[str(p)] = held
    out: dict[str, dict[str, list[str]]] = {}
    for scale in sorted({int(s) for s in scales}):
        per_file = {}
        for p, names in names_by_file.items():
            pool = len(names) if demos_per_task is None else min(int(demos_per_task), len(names))
            frac = pool * scale / 100 / len(names)
            per_file[p] = nested_subsets({p: names}, [frac], seed)[frac][p]
        out[str(scale)] = per_file
    out[HELDOUT_KEY] = heldout
    with open(out_json, "w") as fh:
        json.dump(out, fh, indent=1, sort_keys=True)
    return out
