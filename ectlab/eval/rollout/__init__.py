"""Vectorized policy evaluation: many envs in lockstep, batched inference, parquet records.

Policy interface. A policy is any object with::

    act(obs: dict[str, np.ndarray], texts: list[str]) -> np.ndarray   # (B, H, 7) action chunks

``obs`` holds the env observation keys stacked over the batch (``agentview_rgb`` /
``eye_in_hand_rgb`` (B, S, S, 3) uint8, ``ee_pos`` (B, 3), ``ee_quat`` (B, 4),
``gripper_qpos`` (B, 1), ``joint_pos`` (B, 6), float32) and ``texts`` the delivered
instructions. If ``act`` also accepts ``keys``, it receives one ``(episode key, chunk
index)`` per row, so a stochastic policy can draw its noise per episode and give the same
result however episodes are batched (:class:`FlowPolicyAdapter` does).

Every chunk is checked before any of it reaches an env (:func:`check_chunks`, for every
policy: ectlab's adapters, external factories, remote servers): (B, H, 7) with H >= 1,
numeric, all finite.  Anything else stops the rollout with :class:`PolicyActionError`
naming the policy, the episode and the step; :func:`evaluate` then returns nothing, so the
job writes no records.

Episode schedule (exactly, for every episode):

1. ``env.reset()``, then ``env.set_state(episode.init_state)``;
2. ``settle_steps`` control steps of the zero action with the gripper open
   (``[0, 0, 0, 0, 0, 0, -1]``), no policy call;
3. ``horizon`` policy steps, ``horizon`` being the suite's (:func:`suite_horizons`: the
   longest demonstration of the suite plus a margin, or configured): the policy is called
   on the current observation, the first ``n_exec`` actions of its chunk are executed
   open-loop (fewer if the chunk is shorter or the horizon ends), then it is called again.

Termination (LIBERO's rule, which LIBERO-PRO and the paper inherit): the episode ends
at the first executed step after which all of its goal predicates hold
(``terminate_on_success``, the default; LIBERO's env returns ``done`` then), or when the
``horizon`` policy steps are used up.  ``success`` is the conjunction of the goal
predicates on the *terminal* state (paper App. A: the predicate at episode termination).
Our predicates are not transient: ``on`` / ``in`` require the object at rest and released
by the gripper (:mod:`ectlab.tasks.predicates`), so a grasp passing over the goal or a
contact never ends an episode.  With ``terminate_on_success=False`` every episode runs all
``settle_steps + horizon`` steps and the state after the last one is scored.
``first_success_step`` is the first executed step after which all goals held (counting
settle steps; None if never); ``source_success`` scores the *source* task's predicates on
the same terminal state (source completion under a perturbation).

Choice events (what the behaviour labels read, :mod:`ectlab.eval.labels`): after every
policy step, ``first_grasp_step`` / ``first_grasp_object`` record the first object in
contact with a finger and lifted ``GRASP_LIFT`` above its initial height, and
``first_pull_step`` / ``first_pull_fixture`` the first drawer pulled ``PULL_TRAVEL`` open;
``final_places`` maps every object to where it rests at the terminal state (the first of
``on:<fixture>``, ``in:<fixture>``, ``at:<region>`` whose predicate holds, else null);
``scene_json`` is the episode's scene.

Lockstep. Envs advance one chunk at a time: every active env needs a new chunk at the
same moment, so one batched ``act`` call serves them all. ``workers > 0`` additionally
spreads the envs over that many subprocesses (each executes its envs' chunks), the
policy staying in the calling process. With a row-wise deterministic policy the records
do not depend on ``n_envs`` or ``workers`` (tested).

The package, one room a module (every public name is re-exported here):

* :mod:`.config` -- :class:`RolloutConfig`, :data:`DEFAULT_HORIZONS`, :func:`suite_horizons`;
* :mod:`.runner` -- :class:`EpisodeRunner` (one episode: schedule, termination, choice
  events, the record) and :func:`final_places`;
* :mod:`.pool` -- :class:`RunnerPool`, the runner slots here or in worker subprocesses;
* :mod:`.lockstep` -- :func:`evaluate`, :func:`evaluate_checkpoint` and the action check
  (:func:`check_chunks`, :class:`PolicyActionError`);
* :mod:`.records` -- :data:`RECORD_FIELDS`, :func:`write_records`, :func:`read_records`;
* :mod:`.filmstrips` -- :func:`save_filmstrips`.

The policy adapter and checkpoint loading live beside the package, in
:mod:`ectlab.eval.policy_adapter` (:class:`FlowPolicyAdapter`, :func:`load_policy_checked`,
:class:`CheckpointError`; re-exported here).
"""
from __future__ import annotations

from ..policy_adapter import CheckpointError, FlowPolicyAdapter, load_policy_checked
from .config import DEFAULT_HORIZONS, RolloutConfig, suite_horizons
from .filmstrips import save_filmstrips
from .lockstep import ACTION_DIM, OBS_KEYS, PolicyActionError, check_chunks, evaluate, evaluate_checkpoint
from .pool import RunnerPool
from .records import MODEL_FIELDS, RECORD_FIELDS, read_records, records_frame, write_records
from .runner import (FIRST_CLOSE_THRESHOLD, GRASP_LIFT, PULL_TRAVEL, SETTLE_ACTION, EpisodeRunner, final_places,
                     place_candidates)

__all__ = [
    "RolloutConfig", "DEFAULT_HORIZONS", "suite_horizons",
    "EpisodeRunner", "final_places", "place_candidates", "SETTLE_ACTION", "FIRST_CLOSE_THRESHOLD", "GRASP_LIFT",
    "PULL_TRAVEL",
    "RunnerPool",
    "evaluate", "evaluate_checkpoint", "OBS_KEYS", "ACTION_DIM", "PolicyActionError", "check_chunks",
    "MODEL_FIELDS", "RECORD_FIELDS", "records_frame", "write_records", "read_records",
    "save_filmstrips",
    "FlowPolicyAdapter", "load_policy_checked", "CheckpointError",
]
