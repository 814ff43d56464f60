"""One ectlab task as a :class:`gymnasium.Env`, stepped exactly as the evaluation steps it.

An episode is an evaluation episode of one cell (:func:`ectlab.eval.cells.make_episodes`):
the ``id`` cell draws its scene from the task's training layout distribution, the other
cells apply their generators to that base scene, and the observation carries the
instruction the cell delivers. ``reset`` and ``step`` go through the evaluation's own
:class:`ectlab.eval.rollout.EpisodeRunner`, so the schedule is the evaluation's:

1. ``reset`` puts the simulator at the episode's stored initial state, runs
   ``settle_steps`` zero actions with the gripper open (no agent input), and returns the
   first observation the policy would see;
2. every ``step`` executes one 7-D action (``ectlab.sim.env``: EEF translation and
   axis-angle rotation deltas, world frame, and the gripper command -1 open / +1 closed,
   each in [-1, 1]; values outside are clipped, as in the evaluation);
3. the episode terminates at the first step after which all goal predicates hold (reward
   1.0, ``terminated=True``; LIBERO's ``done``), and is truncated once the suite's
   evaluation horizon of policy steps is used up (:meth:`RolloutConfig.horizon_for`:
   ``DEFAULT_HORIZONS`` unless ``horizon`` is given, like the config's ``eval.horizon``).

Which episode. ``options={"episode": i}`` gives episode ``i`` of the cell for the
pipeline's master seed ``master_seed`` (the config's ``seed``), i.e. the same scene,
initial state and instruction as episode ``i`` of ``results/episodes/{suite}/{cell}.hdf5``
of a run with that seed. Without it the episode index is drawn from the env's
``np_random``, so ``reset(seed=s)`` always gives the same episode and the same first
observation, and later unseeded resets continue that sequence.
"""
from __future__ import annotations

import string
from functools import lru_cache
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ..data.demos import IMAGE_KEYS, OBS_KEYS
from ..eval.cells import CELLS, PROTOCOLS, Episode, make_episodes
from ..eval.rollout import EpisodeRunner, RolloutConfig
from ..sim import robot
from ..sim.scene import Scene, build_model
from ..tasks.predicates import goal_status
from ..tasks.suites import SUITES, get_task

#: Characters an instruction may contain: English letters, digits, space and punctuation.
#: Every text the instruction language renders (training wording, ``sem`` paraphrases,
#: ``task`` instructions) uses lowercase letters, spaces and commas (tested).
INSTRUCTION_CHARSET = string.ascii_letters + string.digits + " ,.;:'-!?"
#: Longest instruction the observation space admits; the longest text the instruction
#: language renders has about 90 characters (tested over every task, cell and probe rule).
INSTRUCTION_MAX_LENGTH = 256
#: Widening of the joint-range bounds of the proprioception. MuJoCo's joint limits are soft
#: constraints that the position servos and contacts push past: over random saturating
#: (+-1) action episodes the arm joints overshot their ranges by up to 0.18 rad and the
#: gripper opening by up to 0.04 m. The bounds add a quarter turn per arm joint and the
#: gripper's full opening, so every reachable value lies inside (tested).
JOINT_LIMIT_TOL = np.pi / 2               # rad, arm joints
FINGER_LIMIT_TOL = 2 * robot.FINGER_MAX   # m, gripper opening
OPTION_KEYS = ("cell", "episode")
MAX_EPISODE_INDEX = 2 ** 31 - 1


@lru_cache(maxsize=None)
def robot_bounds() -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """(low, high) of every proprioceptive observation, from the robot model itself.

    ``ee_pos``: the robot base position +- the sum of the kinematic chain's link offsets
    from the base to the TCP (a bound on the TCP's distance from the base whatever the
    joint angles); ``ee_quat``: a unit quaternion; ``gripper_qpos``: the two fingers'
    joint ranges summed; ``joint_pos``: the arm joints' ranges; joint ranges widened by
    ``JOINT_LIMIT_TOL`` / ``FINGER_LIMIT_TOL``.
    """
    m = build_model(Scene((), ()))
    site = m.site(robot.TCP_SITE)
    base = m.body("robot_base").id
    reach = float(np.linalg.norm(site.pos))
    b = int(site.bodyid[0])
    while b != base:
        reach += float(np.linalg.norm(m.body_pos[b]))
        b = int(m.body_parentid[b])
    base_pos = np.asarray(robot.BASE_POS, dtype=np.float64)
    joints = np.array([m.joint(n).range for n in robot.JOINT_NAMES], dtype=np.float64)
    fingers = np.array([m.joint(n).range for n in robot.FINGER_JOINTS], dtype=np.float64)
    return {
        "ee_pos": (base_pos - reach, base_pos + reach),
        "ee_quat": (-np.ones(4), np.ones(4)),
        "gripper_qpos": (np.array([fingers[:, 0].sum() - FINGER_LIMIT_TOL]),
                         np.array([fingers[:, 1].sum() + FINGER_LIMIT_TOL])),
        "joint_pos": (joints[:, 0] - JOINT_LIMIT_TOL, joints[:, 1] + JOINT_LIMIT_TOL),
    }


def observation_space(image_size: int) -> spaces.Dict:
    """The demo files' observation keys (``ectlab.data.demos.OBS_KEYS``) plus ``instruction``:
    ``agentview_rgb`` / ``eye_in_hand_rgb`` Box (S, S, 3) uint8; ``ee_pos`` (3,),
    ``ee_quat`` (4,), ``gripper_qpos`` (1,), ``joint_pos`` (6,) Box float32;
    ``instruction`` Text."""
    s = int(image_size)
    out: dict[str, spaces.Space] = {}
    for k in OBS_KEYS:
        if k in IMAGE_KEYS:
            out[k] = spaces.Box(0, 255, (s, s, 3), np.uint8)
        else:
            lo, hi = robot_bounds()[k]
            out[k] = spaces.Box(lo.astype(np.float32), hi.astype(np.float32), dtype=np.float32)
    out["instruction"] = spaces.Text(INSTRUCTION_MAX_LENGTH, min_length=1, charset=INSTRUCTION_CHARSET)
    return spaces.Dict(out)


class EctlabTaskEnv(gym.Env):
    """One task of one suite; the cell, seed and episode pick the scene and instruction.

    Parameters
    ----------
    suite, task: the task (``ectlab.tasks.suites``); registered ids fill them in.
    cell: the default evaluation cell (``ectlab.eval.cells.CELLS``); ``reset(options=
        {"cell": c})`` overrides it for one episode.
    image_size: square camera resolution in pixels.
    control_hz, physics_dt: control frequency (Hz) and MuJoCo timestep (s), as ``sim`` in the config.
    horizon: policy steps before truncation: None (the evaluation's per-suite default),
        an int, or {suite: int} (the config's ``eval.horizon``).
    settle_steps: zero actions (gripper open) run inside ``reset`` (``eval.settle_steps``).
    protocol: which instruction is delivered (``fixed``: the cell's own; ``release``: always
        the training instruction, LIBERO-PRO's released code).
    master_seed: the pipeline's master seed that the episodes derive from.
    render_mode: None or ``"rgb_array"`` (the agent-view frame).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 20}

    def __init__(self, suite: str, task: str, cell: str = "id", image_size: int = 64,
                 control_hz: float = 20.0, physics_dt: float = 0.002,
                 horizon: int | dict[str, int] | None = None, settle_steps: int = 10,
                 protocol: str = "fixed", master_seed: int = 0, render_mode: str | None = None):
        if suite not in SUITES:
            raise ValueError(f"unknown suite {suite!r}; known: {list(SUITES)}")
        self.task_spec = get_task(suite, task)          # KeyError naming the known tasks
        _check_cell(cell)
        if protocol not in PROTOCOLS:
            raise ValueError(f"unknown protocol {protocol!r}; known: {list(PROTOCOLS)}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"unsupported render_mode {render_mode!r}; supported: "
                             f"{self.metadata['render_modes']} or None")
        if int(image_size) < 1:
            raise ValueError(f"image_size must be a positive number of pixels, got {image_size!r}")
        if int(settle_steps) < 0:
            raise ValueError(f"settle_steps must be >= 0, got {settle_steps!r}")
        self.suite, self.task, self.cell = suite, task, cell
        self.image_size = int(image_size)
        self.control_hz, self.physics_dt = float(control_hz), float(physics_dt)
        self.protocol, self.master_seed = protocol, int(master_seed)
        self.render_mode = render_mode
        self.rollout_cfg = RolloutConfig(horizon=horizon, settle_steps=int(settle_steps), n_envs=1,
                                         image_size=self.image_size, terminate_on_success=True)
        self.horizon = self.rollout_cfg.horizon_for(suite)
        if self.horizon < 1:
            raise ValueError(f"horizon must be >= 1 policy step, got {self.horizon}")
        self.metadata = {**type(self).metadata, "render_fps": self.control_hz}
        self.action_space = spaces.Box(-1.0, 1.0, (7,), np.float32)
        self.observation_space = observation_space(self.image_size)
        self.episode: Episode | None = None          # the current episode (scene, goals, texts)
        self._runner = EpisodeRunner(self.rollout_cfg)
        self._cells_cache: dict = {}                  # make_episodes' initial-state env
        self._last_frame: np.ndarray | None = None
        self._finished = True

    # ------------------------------------------------------------------ access
    @property
    def sim(self):
        """The underlying :class:`ectlab.sim.env.ManipulationEnv` (privileged access: ground truth)."""
        if self._runner.env is None:
            raise RuntimeError("call reset() first")
        return self._runner.env

    # ------------------------------------------------------------------ gym API
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        options = dict(options or {})
        unknown = sorted(set(options) - set(OPTION_KEYS))
        if unknown:
            raise ValueError(f"unknown reset option(s) {unknown}; known: {list(OPTION_KEYS)}")
        cell = options.get("cell", self.cell)
        _check_cell(cell)
        # drawn even when the episode is given, so the generator's sequence does not depend on options
        drawn = int(self.np_random.integers(0, MAX_EPISODE_INDEX))
        index = options.get("episode", drawn)
        if isinstance(index, bool) or not isinstance(index, (int, np.integer)) or index < 0:
            raise ValueError(f"option 'episode' must be a non-negative int, got {index!r}")
        self.episode = make_episodes(self.suite, self.task, cell, 1, self.master_seed,
                                     image_size=self.image_size, control_hz=self.control_hz,
                                     physics_dt=self.physics_dt, protocol=self.protocol,
                                     start=int(index), env_cache=self._cells_cache)[0]
        obs = self._runner.start(self.episode, self.horizon)
        self._finished = False
        return self._obs(obs), self._info()

    def step(self, action):
        if self.episode is None or self._finished:
            raise RuntimeError("the episode is over (terminated or truncated) or was never started; "
                               "call reset() first")
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (7,):
            raise ValueError(f"action must have shape (7,), got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"action must be finite, got {a.tolist()}")
        r = self._runner
        obs = r.run(a[None, :], 1)
        if obs is None:
            obs = r.observe()
        terminated = r.first_success is not None
        truncated = not terminated and r.policy_steps >= self.horizon
        self._finished = terminated or truncated
        info = self._info()
        if self._finished:
            info["record"] = r.finish()
        return self._obs(obs), (1.0 if terminated else 0.0), terminated, truncated, info

    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() was called without a render_mode; make the env with "
                            "render_mode='rgb_array' to get agent-view frames")
            return None
        if self._last_frame is None:
            raise RuntimeError("call reset() before render()")
        return self._last_frame.copy()

    def close(self):
        self._runner.close()
        env = self._cells_cache.pop("env", None)
        if env is not None:
            env.close()
        self._last_frame = None

    # ------------------------------------------------------------------ helpers
    def _obs(self, raw: dict) -> dict:
        out = {k: np.array(raw[k], copy=True) for k in OBS_KEYS}
        out["instruction"] = self.episode.instruction
        self._last_frame = out["agentview_rgb"].copy()
        return out

    def _info(self) -> dict:
        ep, r = self.episode, self._runner
        status = goal_status(r.env, ep.goals)
        return {
            "success": bool(all(status)), "goal_status": [bool(s) for s in status],
            "suite": ep.suite, "task": ep.task, "cell": ep.cell, "episode": int(ep.episode),
            "counterfactual": bool(ep.counterfactual), "instruction": ep.instruction,
            "cell_instruction": ep.cell_instruction, "source_instruction": ep.source_instruction,
            "goals": [list(g) for g in ep.goals], "rule": ep.info.get("rule"),
            "policy_steps": int(r.policy_steps), "horizon": int(self.horizon),
        }


def _check_cell(cell) -> None:
    if cell not in CELLS:
        raise ValueError(f"unknown cell {cell!r}; known: {list(CELLS)}")
