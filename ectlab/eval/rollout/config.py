"""Rollout settings (:class:`RolloutConfig`) and evaluation horizons: the per-suite
defaults (:data:`DEFAULT_HORIZONS`) and :func:`suite_horizons` (the longest demonstration
of a suite plus a margin)."""
from __future__ import annotations

import math
import os
from dataclasses import dataclass
from typing import Sequence

#: Fallback horizons (policy steps) when no demo files are given. They cover the longest
#: successful oracle episode of each suite over all six cells (spatial 159, object 349,
#: goal 348, long 270 control steps; 40 tasks x 6 cells x 3 episodes plus 10 episodes of
#: swap and task per task) with a margin. Default-setting expert demos are shorter
#: (longest about 150 / 145 / 155 / 266).
DEFAULT_HORIZONS = {"spatial": 220, "object": 400, "goal": 400, "long": 340}


@dataclass
class RolloutConfig:
    horizon: int | dict[str, int] | None = None   # policy steps; per suite; None: DEFAULT_HORIZONS
    n_exec: int = 8              # actions of each chunk executed open-loop before replanning
    settle_steps: int = 10       # zero actions (gripper open) before the policy acts
    n_envs: int = 8              # envs stepped in lockstep (1 = one env at a time)
    workers: int = 0             # subprocesses holding the envs (0: in this process)
    record_every: int = 5        # subsampling of the recorded trajectories (steps)
    image_size: int | None = None   # camera resolution; None: the episode's
    check_every: int = 1         # steps between checks for first_success_step
    torch_threads: int | None = None  # torch intra-op threads during evaluate (None: leave as set);
    #                                  1 is far faster for small policies on a busy machine
    terminate_on_success: bool = True  # end an episode at the first step its goals all hold (LIBERO's done)

    def horizon_for(self, suite: str) -> int:
        h = self.horizon
        if h is None:
            return DEFAULT_HORIZONS[suite]
        if isinstance(h, dict):
            return int(h[suite]) if suite in h else DEFAULT_HORIZONS[suite]
        return int(h)


def suite_horizons(demo_files: dict[str, Sequence[str | os.PathLike]], margin_frac: float = 0.2,
                   margin_min: int = 30, at_least: dict[str, int] | None = None) -> dict[str, int]:
    """Per-suite horizon: longest demo + max(margin_min, margin_frac * longest) steps, and
    at least ``at_least[suite]`` (e.g. the longest oracle episode of the suite's
    counterfactual cells, which can exceed every source demonstration).

    ``demo_files``: {suite: [demo HDF5 paths]}; a missing or corrupt file raises
    :class:`ectlab.data.demos.DemoFileError` naming it.
    """
    from ...io import demo_names, open_demo_file
    out = {}
    for suite, paths in demo_files.items():
        longest = 0
        for p in paths:
            with open_demo_file(p) as f:
                for n in demo_names(f):
                    longest = max(longest, int(f["data"][n].attrs["num_samples"]))
        if longest == 0:
            raise ValueError(f"suite {suite!r}: no demonstrations in {list(paths)}")
        out[suite] = max(int(longest + max(margin_min, math.ceil(margin_frac * longest))),
                         int((at_least or {}).get(suite, 0)))
    return out
