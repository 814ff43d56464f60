"""RL post-training of the flow-matching policies with PPO (pi-RL style; paper App. G.4).

* :mod:`.agent` -- :class:`FlowActorCritic`: the Flow-Noise chain (a few stochastic Euler
  steps, so that a sampled chunk has a Gaussian log-probability) and a value head on the
  observation tokens;
* :mod:`.ppo` -- :class:`Rollout`, :func:`gae`, the clipped objective and one PPO update;
* :mod:`.loop` -- :func:`run_ppo`: rollouts and updates, the resumable checkpoint (the
  training checkpoint's format) and the training-time success curve;
* :mod:`.config` -- :class:`RLConfig` (the ``rl:`` config block);
* :mod:`.rollouts` -- fresh ``id``-cell episodes whose scenes are never a stored evaluation
  episode's, and vectorised chunked rollouts through the evaluation's lockstep runner;
* :mod:`.pipeline` -- one workflow job (:func:`~ectlab.rl.pipeline.rl_job`);
* :mod:`.toy` -- a synthetic chunked MDP with a known optimum (tests, no simulator).

Only the first four are imported here; :mod:`.rollouts` and :mod:`.pipeline` load the
simulator and the evaluation code.
"""
from __future__ import annotations

from .agent import FlowActorCritic, ValueHead, gaussian_log_prob
from .config import RATIO_LEVELS, RLConfig
from .loop import CHECKPOINT, CURVE, CURVE_FIELDS, run_ppo
from .ppo import Rollout, clipped_objective, gae, make_optimizer, ppo_update

__all__ = ["FlowActorCritic", "ValueHead", "gaussian_log_prob", "RLConfig", "RATIO_LEVELS", "run_ppo", "CHECKPOINT",
           "CURVE", "CURVE_FIELDS", "Rollout", "gae", "clipped_objective", "make_optimizer", "ppo_update"]
