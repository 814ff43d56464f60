"""Fixed demonstration budgets of the layout study and the models trained on them.

With a budget of ``B`` demonstrations per task family (``B`` a multiple of 16: four
objects x four layouts), the selections are (paper App. H.1 "Data budgets"):

=====================  =====================================================================
selection              demos
=====================  =====================================================================
``standard``           ``B / 4`` per object, all in the original layout (the paper's 100 per object)
``quarter``            ``B / 16`` per object in the original layout (Standard on a quarter budget)
``multi``              ``B / 16`` per object in each of the four layouts (the paper's 25 per
                       object and layout): the original-layout part is ``quarter``
``multi_companion``    ``multi`` without the layouts that coincide with the Swap cell's
                       configuration (:func:`swap_excluded_layouts`): ``3 B / 16`` per object
=====================  =====================================================================

Each (task, layout) file's demo names are permuted once with a generator seeded by
``derive_seed(seed, "layout-budget", task, layout)`` and a selection takes the first
``k`` names of that permutation (natural order in the output), so the smaller selections
are nested in the larger ones, the counts are exact, and the draw depends only on the
seed and the file's names.

Models (:data:`MODELS`), all with the same number of updates (compute-matched):

=================================  ===================  ==================  =====================
model                              training mode        selection           pairs
=================================  ===================  ==================  =====================
``standard``                       standard             standard            --
``standard_quarter``               standard             quarter             --
``ect_data``                       ect_data             multi               -- (independent)
``ect_data_ect_loss``              original_ect_loss    multi               natural
``ect_data_companion``             ect_data             multi_companion     --
``ect_data_ect_loss_companion``    original_ect_loss    multi_companion     natural
``constructed_ect_data``           ect_data             multi               constructed
``constructed_ect_data_ect_loss``  ect_loss             multi               constructed
=================================  ===================  ==================  =====================

Every demo of the study is an original (physically demonstrated, here by the expert), so
``ect_data`` without a pair index trains on the pooled multi-layout originals, and
``original_ect_loss`` over natural pairs (:mod:`ectlab.training.natural_pairs`: same
instruction, i.e. same object, in a different layout, where that object sits at the
mirrored slot) is the paper's "ECT data + ECT loss".  The CALVIN analog reads the
multi-layout data as CALVIN's original data: its "Standard" is ``ect_data``, its
"original data + ECT loss" is ``ect_data_ect_loss``, and its constructed rows add mirror
counterparts (:func:`ectlab.data.counterparts.build_counterparts`) of the selected originals.
"""
from __future__ import annotations

import json
import os
from dataclasses import dataclass
from typing import Mapping

import numpy as np

from ..io.atomic import atomic_path
from ..seeding import derive_seed
from .family import (BASE_LAYOUT, LAYOUT_CELLS, LAYOUT_NAMES, SWAP_PAIR, TASKS, coinciding_layouts, nominal_scene,
                     swap_scene)

SELECTIONS = ("standard", "quarter", "multi", "multi_companion")


@dataclass(frozen=True)
class ModelSpec:
    name: str
    mode: str                     # TrainConfig.mode
    selection: str                # one of SELECTIONS
    pairs: str | None             # None | "natural" | "constructed"
    cells: tuple[str, ...]        # evaluation cells of this model
    companion: bool = False


_NO_SWAP = tuple(c for c in LAYOUT_CELLS if c != "swap")
MODELS: dict[str, ModelSpec] = {m.name: m for m in [
    ModelSpec("standard", "standard", "standard", None, LAYOUT_CELLS),
    ModelSpec("standard_quarter", "standard", "quarter", None, LAYOUT_CELLS),
    ModelSpec("ect_data", "ect_data", "multi", None, _NO_SWAP),
    ModelSpec("ect_data_ect_loss", "original_ect_loss", "multi", "natural", _NO_SWAP),
    ModelSpec("ect_data_companion", "ect_data", "multi_companion", None, ("swap",), companion=True),
    ModelSpec("ect_data_ect_loss_companion", "original_ect_loss", "multi_companion", "natural", ("swap",),
              companion=True),
    ModelSpec("constructed_ect_data", "ect_data", "multi", "constructed", _NO_SWAP),
    ModelSpec("constructed_ect_data_ect_loss", "ect_loss", "multi", "constructed", _NO_SWAP),
]}
CALVIN_MODELS = ("constructed_ect_data", "constructed_ect_data_ect_loss")


def model_names(companions: bool = True, calvin: bool = True) -> list[str]:
    """The models the study trains (companions and the CALVIN analog's constructed rows optional)."""
    return [m for m, s in MODELS.items()
            if (companions or not s.companion) and (calvin or m not in CALVIN_MODELS)]


def check_budget(budget: int) -> int:
    b = int(budget)
    if b < 16 or b % 16:
        raise ValueError(f"layout_study budget must be a positive multiple of 16 (4 objects x 4 layouts), got {budget}")
    return b


def demos_needed(budget: int) -> dict[str, int]:
    """Demos to generate per (task, layout) file: ``B / 4`` in the original layout, ``B / 16`` elsewhere."""
    b = check_budget(budget)
    return {lay: (b // 4 if lay == BASE_LAYOUT else b // 16) for lay in LAYOUT_NAMES}


def swap_excluded_layouts() -> list[str]:
    """Training layouts that coincide with the Swap cell's configuration for either target
    (the nominal original layout with the two Swap objects exchanged); the companions are
    trained without them."""
    scene = swap_scene(nominal_scene(BASE_LAYOUT))
    out = sorted({lay for t in SWAP_PAIR for lay in coinciding_layouts(scene, t)})
    if not out:
        raise RuntimeError("no training layout coincides with the Swap configuration; the companions "
                           "would exclude nothing")
    return out


def _natural(name: str):
    tail = name.rsplit("_", 1)[-1]
    return (int(tail), name) if tail.isdigit() else (1 << 62, name)


def budget_selections(names: Mapping[tuple[str, str], list[str]], budget: int, seed: int,
                      exclude: list[str] | None = None) -> dict[str, dict[tuple[str, str], list[str]]]:
    """Selections (module docstring) from the demo names of every (task, layout) file:
    ``{selection: {(task, layout): [demo names]}}``.  A file with fewer demos than its
    selection needs raises ValueError naming it."""
    need = demos_needed(budget)
    b = int(budget)
    exclude = list(swap_excluded_layouts() if exclude is None else exclude)
    out: dict[str, dict] = {s: {} for s in SELECTIONS}
    for task in TASKS:
        for lay in LAYOUT_NAMES:
            key = (task, lay)
            if key not in names:
                raise KeyError(f"no demo file for task {task!r} in layout {lay!r}")
            avail = sorted(set(names[key]), key=_natural)
            if len(avail) < need[lay]:
                raise ValueError(f"{task}/{lay}: {len(avail)} demos, the budget {b} needs {need[lay]}")
            rng = np.random.Generator(np.random.PCG64(derive_seed(seed, "layout-budget", task, lay)))
            perm = [avail[i] for i in rng.permutation(len(avail))]

            def first(k):
                return sorted(perm[:k], key=_natural)
            if lay == BASE_LAYOUT:
                out["standard"][key] = first(b // 4)
                out["quarter"][key] = first(b // 16)
            out["multi"][key] = first(b // 16)
            if lay not in exclude:
                out["multi_companion"][key] = first(b // 16)
    return out


def write_selections(demo_files: Mapping[tuple[str, str], str], out_json: str, *, budget: int, seed: int,
                     exclude: list[str] | None = None) -> dict:
    """Read the names of every demo file, compute :func:`budget_selections` and write
    ``{"budget", "seed", "excluded_layouts", "selections": {selection: {file path: [names]}}}``."""
    from ..data.demos import demo_names, open_demo_file
    names = {}
    for key, path in demo_files.items():
        with open_demo_file(path) as f:
            names[key] = demo_names(f)
    sel = budget_selections(names, budget, seed, exclude)
    excl = list(swap_excluded_layouts() if exclude is None else exclude)
    doc = {"budget": int(budget), "seed": int(seed), "excluded_layouts": excl,
           "selections": {s: {demo_files[k]: v for k, v in sel[s].items()} for s in SELECTIONS}}
    os.makedirs(os.path.dirname(os.path.abspath(out_json)), exist_ok=True)
    with atomic_path(out_json) as tmp, open(tmp, "w") as fh:
        json.dump(doc, fh, indent=1, sort_keys=True)
        fh.write("\n")
    return doc


def read_selection(selections_json: str, selection: str) -> dict[str, list[str]]:
    """``{file path: [demo names]}`` of one selection of a :func:`write_selections` file."""
    try:
        with open(selections_json) as fh:
            doc = json.load(fh)
    except (OSError, json.JSONDecodeError) as e:
        raise ValueError(f"layout-study selections unreadable: {selections_json} ({e})") from e
    if selection not in doc.get("selections", {}):
        raise KeyError(f"{selections_json} has no selection {selection!r} (has {sorted(doc.get('selections', {}))})")
    return {str(k): list(v) for k, v in doc["selections"][selection].items()}
