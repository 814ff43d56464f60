"""Expert demonstrations of the layout study: one HDF5 file per (task, layout).

Files are in the layout of :mod:`ectlab.data.demos` (robomimic / LIBERO), so the training code
reads them unchanged; each file's attrs and every demo's attrs also carry ``layout_name``
(one of :data:`~ectlab.layout_study.family.LAYOUT_NAMES`).  Every demo is a run of the
scripted expert (:func:`ectlab.data.expert.run_expert`) in a scene drawn from the layout's own
spec (:func:`~ectlab.layout_study.family.layout_spec`): the mirrored layouts are
demonstrated directly, not constructed.  Attempt ``a`` draws everything from
``np.random.default_rng([seed, a])``, so the same arguments give identical files.
"""
from __future__ import annotations

import os

import numpy as np

from ..data.demos import collect_demos
from ..seeding import derive_seed
from .family import LAYOUT_NAMES, SUITE, layout_spec, task_object


def demo_seed(seed: int, task: str, layout: str) -> int:
    """The seed of one (task, layout) file, derived from the master seed."""
    return derive_seed(seed, "layout-demos", task, layout)


def generate_layout_demos(out_path: str | os.PathLike, task: str, layout: str, n_demos: int, max_attempts: int,
                          seed: int, waypoint_noise: float, image_size: int, control_hz: float,
                          physics_dt: float) -> dict:
    """Run the expert in ``layout`` until ``n_demos`` successes (or ``max_attempts``) and write
    the file atomically (:func:`ectlab.data.demos.collect_demos`); too few successes leave
    ``<out>.failed`` and raise RuntimeError."""
    if layout not in LAYOUT_NAMES:
        raise KeyError(f"unknown layout {layout!r}; known: {list(LAYOUT_NAMES)}")
    if int(n_demos) < 1:
        raise ValueError(f"{task}/{layout}: n_demos must be >= 1, got {n_demos}")
    spec = layout_spec(task_object(task), layout)
    r = collect_demos(out_path, spec, f"{task}/{layout}", n_demos=n_demos, max_attempts=max_attempts, seed=seed,
                      waypoint_noise=waypoint_noise, image_size=image_size, control_hz=control_hz,
                      physics_dt=physics_dt,
                      demo_attrs={"instruction": spec.instruction, "suite": SUITE, "task": task, "layout_name": layout},
                      file_attrs={"suite": SUITE, "task": task, "instruction": spec.instruction, "layout_name": layout})
    return {"task": task, "layout": layout, "attempts": r["attempts"], "successes": r["successes"],
            "mean_length": float(np.mean(r["lengths"])), "seconds": r["seconds"]}
