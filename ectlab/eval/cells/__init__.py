"""Perturbation cells (LIBERO-PRO style) and the evaluation episodes they generate.

A *cell* maps a training-distribution episode ``(scene s, instruction l, goals)`` of a task
to a perturbed one. Each declares ``counterfactual``: whether it changes the action the
task requires (paper Table key_trajectory_decomposition, Delta_a):

======  ==============  =====================================================================
cell    counterfactual  what changes
======  ==============  =====================================================================
id      no              nothing: the training distribution and the original instruction
sem     no              the instruction, paraphrased with templates never used in training
                        (:mod:`ectlab.eval.instruction_grammar`); same scene, same goals
obj     no              every object's look (colour, size scale in [0.85, 1.15], texture);
                        types unchanged; an object whose colour the instruction names
                        ("black bowl", "white mug") keeps its colour (texture/scale only)
swap    yes             the positions of a goal-relevant object or fixture and another one
                        are exchanged; instruction unchanged (see :func:`apply_swap`)
task    yes             a new instruction and goal in the same scene, a combination never
                        demonstrated (see :func:`apply_task`)
env     no              table colour, floor colour, light intensity
======  ==============  =====================================================================

Episodes. ``make_episodes(suite, task, cell, n, seed)`` gives ``n`` :class:`Episode`. Episode
``i`` of every cell starts from the same *base* scene (drawn from the task's layout
distribution with seed ``derive_seed(seed, "eval-scene", suite, task, i)``), so cells are
paired; the cell's own draws use ``derive_seed(seed, "eval-cell", suite, task, cell, i)``.
When a cell cannot be applied to a base scene (no valid swap), the base scene is redrawn
with a retry index (recorded in ``info["retry"]``). Everything is deterministic for a seed.

Delivered instruction (paper App. B, LIBERO-PRO issue #14). ``Episode.cell_instruction`` is
the cell's own text (the language the goal predicate scores); ``Episode.instruction`` is
what the policy receives. Under the default ``protocol="fixed"`` every cell delivers its
own text, so ``sem`` and ``task`` deliver the perturbed text and ``id``/``obj``/``swap``/
``env`` deliver the original wording. ``protocol="release"`` reproduces the released
LIBERO-PRO code: the original instruction is delivered in every cell while the predicate
scores the perturbed task.

Storage: :func:`save_episodes` / :func:`load_episodes` (HDF5, one group per episode with
its scene JSON, goals, instructions and the full initial simulator state after reset, the
role of LIBERO's init-state files); :func:`write_cell_file` writes one file per suite and
cell (``<dir>/<suite>/<cell>.hdf5``).

The package, one room a module (every public name is re-exported here):

* :mod:`.registry` -- the cells, :data:`CELL_INFO`, the nuisance / counterfactual split,
  the protocols, :class:`Perturbed` and :class:`CellError`;
* :mod:`.episode` -- the :class:`Episode` record and :func:`delivered_instruction`;
* :mod:`.validity` -- validity geometry: :func:`invalid_reason`, footprints, the drawer's
  sweep, :func:`with_pos` (defined in :mod:`ectlab.tasks.validity`, shared with the
  counterpart stage);
* :mod:`.demonstrated` -- what training demonstrates (every task's instruction, scene
  families and their instruction / goal pairs);
* :mod:`.nuisance` -- the ``id``, ``sem``, ``obj`` and ``env`` cells;
* :mod:`.swap` -- the ``swap`` cell, its candidates and :func:`requirement_change`;
* :mod:`.task` -- the ``task`` cell and its options;
* :mod:`.generation` -- base scenes, :func:`perturb`, initial states, :func:`make_episodes`;
* :mod:`.storage` -- episode files;
* :mod:`.cli` -- ``python -m ectlab.eval.cells``.
"""
from __future__ import annotations

from ...io import EpisodeFileError, as_str, episode_names, open_episode_file
from ...tasks.suites import SUITES
from .cli import main
from .demonstrated import all_task_instructions, family_pairs, same_scene_family
from .episode import Episode, delivered_instruction
from .generation import APPLY, MAX_RETRIES, base_scene, initial_state, make_episodes, make_suite_cell, perturb
from .nuisance import LIGHT_RANGE, SCALE_RANGE, apply_env, apply_id, apply_obj, apply_sem, named_colour_types
from .registry import CELL_INFO, CELLS, COUNTERFACTUAL_CELLS, NUISANCE_CELLS, PROTOCOLS, Cell, CellError, Perturbed
from .storage import FORMAT_VERSION, episode_file, load_episodes, save_episodes, write_cell_file
from .swap import SPATIAL_MARGIN, SWAP_MIN_CHANGE, apply_swap, referent_goals, requirement_change, swap_candidates
from .task import BASKET_PAIR_MAX, PUSHABLE, apply_task, goal_options, task_options, task_text
from .validity import (CABINET_MIN_X, DRAWER_SIDE_MARGIN, MIN_CLEARANCE, PUSH_MIN_REACH, beside_drawer, drawer_sweep,
                       invalid_reason, object_radius, with_pos)

__all__ = [
    # registry
    "CELLS", "CELL_INFO", "Cell", "CellError", "Perturbed", "NUISANCE_CELLS", "COUNTERFACTUAL_CELLS", "PROTOCOLS",
    # episode
    "Episode", "delivered_instruction",
    # validity
    "invalid_reason", "object_radius", "drawer_sweep", "beside_drawer", "with_pos", "MIN_CLEARANCE",
    "CABINET_MIN_X", "DRAWER_SIDE_MARGIN", "PUSH_MIN_REACH",
    # what training demonstrates
    "all_task_instructions", "same_scene_family", "family_pairs",
    # the cells
    "apply_id", "apply_sem", "apply_obj", "apply_env", "named_colour_types", "SCALE_RANGE", "LIGHT_RANGE",
    "apply_swap", "swap_candidates", "requirement_change", "referent_goals", "SWAP_MIN_CHANGE", "SPATIAL_MARGIN",
    "apply_task", "task_options", "goal_options", "task_text", "BASKET_PAIR_MAX", "PUSHABLE",
    # generation
    "APPLY", "perturb", "base_scene", "initial_state", "make_episodes", "make_suite_cell", "MAX_RETRIES",
    # storage (and the I/O layer's episode-file names, re-exported)
    "save_episodes", "load_episodes", "episode_file", "write_cell_file", "FORMAT_VERSION", "EpisodeFileError",
    "open_episode_file", "episode_names", "as_str", "SUITES",
    # command line
    "main",
]
