"""Vectorized policy evaluation: many envs in lockstep, batched inference, parquet records.

Policy interface. A policy is any object with::

    act(obs: dict[str, np.ndarray], texts: list[str]) -> np.ndarray   # (B, H, 7) action chunks

``obs`` holds the env observation keys stacked over the batch (``agentview_rgb`` /
``eye_in_hand_rgb`` (B, S, S, 3) uint8, ``ee_pos`` (B, 3), ``ee_quat`` (B, 4),
``gripper_qpos`` (B, 1), ``joint_pos`` (B, 6), float32) and ``texts`` the delivered
instructions. If ``act`` also accepts ``keys``, it receives one ``(episode key, chunk
index)`` per row, so a stochastic policy can draw its noise per episode and give the same
result however episodes are batched (:class:`FlowPolicyAdapter` does).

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
"""
from __future__ import annotations

import inspect
import json
import math
import os
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from ..progress import Progress
from ..seeding import derive_seed
from ..sim import assets
from ..sim.env import ManipulationEnv
from ..sim.scene import AGENT_CAMERA
from ..tasks.predicates import all_hold, goal_status
from .cells import Episode

OBS_KEYS = ("agentview_rgb", "eye_in_hand_rgb", "ee_pos", "ee_quat", "gripper_qpos", "joint_pos")
MODEL_FIELDS = ("arch", "method", "scale", "seed")
RECORD_FIELDS = MODEL_FIELDS + (
    "suite", "task", "cell", "counterfactual", "episode", "episode_seed", "instruction", "cell_instruction",
    "source_instruction", "rule", "goals", "success", "goal_status", "source_success", "steps", "policy_steps",
    "settle_steps", "n_exec", "first_success_step", "first_source_success_step", "final_ee_pos", "traj",
    "traj_every", "objects_traj", "first_close_step", "first_close_object", "first_close_dist", "n_policy_calls",
    "first_grasp_step", "first_grasp_object", "first_pull_step", "first_pull_fixture", "final_places", "scene_json")
#: Fallback horizons (policy steps) when no demo files are given. They cover the longest
#: successful oracle episode of each suite over all six cells (spatial 159, object 349,
#: goal 348, long 270 control steps; 40 tasks x 6 cells x 3 episodes plus 10 episodes of
#: swap and task per task) with a margin. Default-setting expert demos are shorter
#: (longest about 150 / 145 / 155 / 266).
DEFAULT_HORIZONS = {"spatial": 220, "object": 400, "goal": 400, "long": 340}
SETTLE_ACTION = np.array([0, 0, 0, 0, 0, 0, -1.0])
FIRST_CLOSE_THRESHOLD = 0.0     # a commanded gripper value above this is a "close"
GRASP_LIFT = 0.02               # m an object touching a finger must rise above its start to count as grasped
PULL_TRAVEL = 0.03              # m of drawer travel that counts as the policy pulling a drawer


class CheckpointError(RuntimeError):
    """A checkpoint is missing or cannot be loaded (the message names its path)."""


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
    :class:`ectlab.demos.DemoFileError` naming it.
    """
    from ..io import demo_names, open_demo_file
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


# ----------------------------------------------------------------------------- one episode
def _nearest_object(env: ManipulationEnv) -> tuple[str | None, float]:
    tcp = env.tcp_pos()
    best, name = float("inf"), None
    for o in env.scene.objects:
        t = assets.OBJECT_TYPES[o.type]
        p = env.body_pos(o.name) + np.array([0.0, 0.0, t.grasp_height * o.look.scale])
        d = float(np.linalg.norm(p - tcp))
        if d < best:
            best, name = d, o.name
    return name, best


def _finger_contacts(env: ManipulationEnv) -> set[int]:
    """Body ids in contact with either finger in the current state."""
    m, d = env.model, env.data
    fingers = {m.body("finger_left_link").id, m.body("finger_right_link").id}
    out = set()
    for i in range(d.ncon):
        c = d.contact[i]
        b1, b2 = int(m.geom_bodyid[c.geom1]), int(m.geom_bodyid[c.geom2])
        if b1 in fingers:
            out.add(b2)
        if b2 in fingers:
            out.add(b1)
    return out


def place_candidates(scene) -> list[tuple[str, tuple]]:
    """Every place an object can be released in ``scene``, as (name, goal template with the
    object slot ``None``): ``on:<plate|cabinet>``, ``in:<basket|cabinet drawer>``,
    ``at:<region>`` for the table regions."""
    from ..tasks.spec import REGIONS
    out = []
    for f in scene.fixtures:
        if f.type in ("plate", "cabinet"):
            out.append((f"on:{f.name}", ("on", None, f.name)))
        if f.type in ("basket", "cabinet"):
            out.append((f"in:{f.name}", ("in", None, f.name)))
    out += [(f"at:{r}", ("at", None, r)) for r in REGIONS]
    return out


def final_places(env: ManipulationEnv) -> dict[str, str | None]:
    """Where each object rests at the current state: the first place of :func:`place_candidates`
    whose predicate holds for it (at rest, released), else None."""
    from ..tasks.predicates import holds
    cands = place_candidates(env.scene)
    out = {}
    for o in env.scene.objects:
        out[o.name] = next((name for name, g in cands if holds(env, (g[0], o.name, g[2]))), None)
    return out


class EpisodeRunner:
    """Runs one episode at a time in an env it keeps (rebuilt only when the structure changes)."""

    def __init__(self, cfg: RolloutConfig):
        self.cfg = cfg
        self.env: ManipulationEnv | None = None
        self.ep: Episode | None = None

    def _env_for(self, ep: Episode) -> ManipulationEnv:
        size = self.cfg.image_size or ep.image_size
        scene = ep.scene
        env = self.env
        substeps = max(1, int(round(1.0 / (ep.control_hz * ep.physics_dt))))
        if (env is not None and env.image_size == size and env.same_structure(scene)
                and env.substeps == substeps and env.model.opt.timestep == ep.physics_dt):
            env.set_scene(scene)
        else:
            if env is not None:
                env.close()
            env = ManipulationEnv(scene, size, ep.control_hz, ep.physics_dt, render=True)
            self.env = env
        return env

    def start(self, ep: Episode, horizon: int, frames: int = 0, video: bool = False) -> dict:
        """Reset to the episode's initial state, run the settle steps; returns the first policy observation.
        ``frames``: agentview frames to keep, evenly spaced; ``video``: keep the agentview frame of
        every control step too."""
        self.ep, self.horizon = ep, int(horizon)
        env = self._env_for(ep)
        env.render_enabled = False
        env.reset()
        env.set_state(ep.init_state)
        self.t = 0
        self.policy_steps = 0
        self.first_success = None
        self.first_source = None
        self.first_close = (None, None, None)
        self.first_grasp = (None, None)
        self.first_pull = (None, None)
        m = env.model
        self._obj_bodies = {int(m.body(o.name).id): o.name for o in env.scene.objects}
        self._obj_z0 = {o.name: float(env.body_pos(o.name)[2]) for o in env.scene.objects}
        self._cabinets = [f.name for f in env.scene.fixtures if f.type == "cabinet"]
        self._slide0 = {c: env.joint_value(f"{c}_slide") for c in self._cabinets}
        self.traj: list[list[float]] = []
        self.obj_traj: dict[str, list[list[float]]] = {o.name: [] for o in env.scene.objects}
        self.n_calls = 0
        total = self.cfg.settle_steps + self.horizon
        self.frame_steps = (sorted({int(round(v)) for v in np.linspace(0, total, frames)}) if frames else [])
        self.frames: list[np.ndarray] = []
        self.video: list[np.ndarray] | None = [] if video else None
        self._sample()
        for _ in range(self.cfg.settle_steps):
            self._step(SETTLE_ACTION, policy=False)
        return self._observe()

    def _sample(self) -> None:
        env = self.env
        if self.t % self.cfg.record_every == 0 or self.t == self.cfg.settle_steps + self.horizon:
            p = env.tcp_pos()
            self.traj.append([float(p[0]), float(p[1]), float(p[2]), env.gripper_opening()])
            for name in self.obj_traj:
                q = env.body_pos(name)
                self.obj_traj[name].append([float(q[0]), float(q[1]), float(q[2])])
        strip = self.t in self.frame_steps
        if strip or self.video is not None:
            env.render_enabled = True
            img = env.render(AGENT_CAMERA)
            env.render_enabled = False
            if strip:
                self.frames.append(img)
            if self.video is not None:
                self.video.append(img)

    def _step(self, action: np.ndarray, policy: bool) -> None:
        env = self.env
        a = np.clip(np.asarray(action, dtype=float), -1.0, 1.0)
        if policy and self.first_close[0] is None and a[6] > FIRST_CLOSE_THRESHOLD:
            name, d = _nearest_object(env)
            self.first_close = (self.t, name, d)
        env.step(a)
        self.t += 1
        if policy:
            self.policy_steps += 1
            self._events()
        if self.t % self.cfg.check_every == 0:
            if self.first_success is None and all_hold(env, self.ep.goals):
                self.first_success = self.t
            if self.first_source is None and all_hold(env, self.ep.source_goals):
                self.first_source = self.t
        self._sample()

    def _events(self) -> None:
        """Choice events after a policy step: the first object grasped (touching a finger and
        lifted ``GRASP_LIFT`` above its start) and the first drawer pulled ``PULL_TRAVEL``."""
        env = self.env
        if self.first_grasp[0] is None:
            touching = _finger_contacts(env)
            for b, name in self._obj_bodies.items():
                if b in touching and env.body_pos(name)[2] > self._obj_z0[name] + GRASP_LIFT:
                    self.first_grasp = (self.t, name)
                    break
        if self.first_pull[0] is None:
            for c in self._cabinets:
                if env.joint_value(f"{c}_slide") - self._slide0[c] >= PULL_TRAVEL:
                    self.first_pull = (self.t, c)
                    break

    def observe(self) -> dict:
        """The current observation, both cameras rendered."""
        self.env.render_enabled = True
        obs = self.env.observe()
        self.env.render_enabled = False
        return obs

    _observe = observe

    @property
    def done(self) -> bool:
        if self.cfg.terminate_on_success and self.first_success is not None:
            return True
        return self.policy_steps >= self.horizon

    def run(self, actions: np.ndarray, n_exec: int) -> dict | None:
        """Execute up to ``n_exec`` actions of a chunk; the next observation, or None when done."""
        self.n_calls += 1
        chunk = np.asarray(actions, dtype=float).reshape(-1, 7)
        for a in chunk[:max(1, n_exec)]:
            if self.done:
                break
            self._step(a, policy=True)
        return None if self.done else self._observe()

    def finish(self) -> dict:
        env, ep = self.env, self.ep
        status = goal_status(env, ep.goals)
        src = goal_status(env, ep.source_goals)
        p = env.tcp_pos()
        rec = {
            "suite": ep.suite, "task": ep.task, "cell": ep.cell, "counterfactual": bool(ep.counterfactual),
            "episode": int(ep.episode), "episode_seed": int(ep.seed), "instruction": ep.instruction,
            "cell_instruction": ep.cell_instruction, "source_instruction": ep.source_instruction,
            "rule": ep.info.get("rule"), "goals": json.dumps([list(g) for g in ep.goals]),
            "success": bool(all(status)), "goal_status": [bool(s) for s in status],
            "source_success": bool(all(src)), "steps": int(self.t), "policy_steps": int(self.policy_steps),
            "settle_steps": int(self.cfg.settle_steps), "n_exec": int(self.cfg.n_exec),
            "first_success_step": self.first_success, "first_source_success_step": self.first_source,
            "final_ee_pos": [float(v) for v in p], "traj": self.traj, "traj_every": int(self.cfg.record_every),
            "objects_traj": json.dumps(self.obj_traj, sort_keys=True),
            "first_close_step": self.first_close[0], "first_close_object": self.first_close[1],
            "first_close_dist": self.first_close[2], "n_policy_calls": int(self.n_calls),
            "first_grasp_step": self.first_grasp[0], "first_grasp_object": self.first_grasp[1],
            "first_pull_step": self.first_pull[0], "first_pull_fixture": self.first_pull[1],
            "final_places": json.dumps(final_places(env), sort_keys=True), "scene_json": ep.scene_json,
        }
        if self.frame_steps:
            rec["_frames"] = self.frames
        if self.video is not None:
            rec["_video"] = self.video
        return rec

    def close(self) -> None:
        if self.env is not None:
            self.env.close()
            self.env = None


# ----------------------------------------------------------------------------- workers
def _worker_main(conn, cfg_dict: dict, n_slots: int) -> None:  # pragma: no cover - runs in a subprocess
    cfg = RolloutConfig(**cfg_dict)
    runners = [EpisodeRunner(cfg) for _ in range(n_slots)]
    try:
        while True:
            msg = conn.recv()
            if msg is None:
                break
            out = []
            for op, slot, *args in msg:
                r = runners[slot]
                if op == "start":
                    out.append(r.start(*args))
                elif op == "run":
                    obs = r.run(*args)
                    out.append((obs, r.finish() if obs is None else None))
            conn.send(out)
    finally:
        for r in runners:
            r.close()


class _Pool:
    """Slots 0..n-1, each an EpisodeRunner here or in one of ``workers`` subprocesses."""

    def __init__(self, cfg: RolloutConfig, n: int):
        self.cfg, self.n = cfg, n
        self.procs, self.conns = [], []
        if cfg.workers <= 0:
            self.local = [EpisodeRunner(cfg) for _ in range(n)]
            return
        import multiprocessing as mp
        ctx = mp.get_context("spawn")
        w = min(cfg.workers, n)
        self.owner = [s % w for s in range(n)]
        self.index = [s // w for s in range(n)]
        for k in range(w):
            a, b = ctx.Pipe()
            slots = sum(1 for s in range(n) if s % w == k)
            p = ctx.Process(target=_worker_main, args=(b, asdict(cfg), slots), daemon=True)
            p.start()
            self.procs.append(p)
            self.conns.append(a)

    def call(self, ops: list[tuple]) -> list:
        """ops: (op, slot, *args) -> results in the same order."""
        if not self.procs:
            out = []
            for op, slot, *args in ops:
                r = self.local[slot]
                if op == "start":
                    out.append(r.start(*args))
                else:
                    obs = r.run(*args)
                    out.append((obs, r.finish() if obs is None else None))
            return out
        per = [[] for _ in self.conns]
        where = []
        for i, (op, slot, *args) in enumerate(ops):
            k = self.owner[slot]
            where.append((k, len(per[k])))
            per[k].append((op, self.index[slot], *args))
        for k, msgs in enumerate(per):
            if msgs:
                self.conns[k].send(msgs)
        res = [self.conns[k].recv() if msgs else [] for k, msgs in enumerate(per)]
        return [res[k][j] for k, j in where]

    def close(self) -> None:
        if not self.procs:
            for r in self.local:
                r.close()
            return
        for c in self.conns:
            try:
                c.send(None)
            except (BrokenPipeError, OSError):
                pass
        for p in self.procs:
            p.join(timeout=10)
            if p.is_alive():
                p.terminate()


# ----------------------------------------------------------------------------- evaluate
def _stack(obs_list: list[dict]) -> dict[str, np.ndarray]:
    return {k: np.stack([o[k] for o in obs_list]) for k in obs_list[0] if k in OBS_KEYS}


def _progress_desc(info: dict) -> str:
    """``evaluate arch/method/s<scale>/seed<seed>`` (the fields that are set)."""
    parts = [str(info[k]) for k in ("arch", "method") if info.get(k) is not None]
    parts += [f"{p}{info[k]}" for k, p in (("scale", "s"), ("seed", "seed")) if info.get(k) is not None]
    return "evaluate " + "/".join(parts) if parts else "evaluate"


def _accepts_keys(policy) -> bool:
    try:
        return "keys" in inspect.signature(policy.act).parameters
    except (TypeError, ValueError):
        return False


def evaluate(policy, episodes: Sequence[Episode], cfg: RolloutConfig | None = None,
             model_info: dict | None = None, frames: int = 0, frame_episodes: Callable | None = None,
             progress: Callable[[int, int], None] | None = None, video: bool = False) -> list[dict]:
    """Roll out ``policy`` on ``episodes``; one record per episode, in the input order.

    ``model_info`` supplies the model fields (arch, method, scale, seed; any extra keys are
    kept as extra columns). ``frames > 0`` captures that many agentview frames per episode
    for which ``frame_episodes(episode)`` is true (all if None) under the record key
    ``_frames`` (see :func:`save_filmstrips`); ``video`` also captures the agentview frame of
    every control step of those episodes (``_video``, (S, S, 3) uint8 each, the initial
    state first). ``progress(done, total)`` is called as episodes finish; a report on
    stderr (:mod:`ectlab.progress`) counts them too.
    """
    cfg = cfg or RolloutConfig()
    info = {k: None for k in MODEL_FIELDS}
    info.update(model_info or {})
    eps = list(episodes)
    if not eps:
        return []
    n = max(1, min(cfg.n_envs, len(eps)))
    with_keys = _accepts_keys(policy)
    bar = Progress(_progress_desc(info), total=len(eps), unit="episode")
    restore_threads = None
    if cfg.torch_threads:
        import torch
        restore_threads = torch.get_num_threads()
        torch.set_num_threads(int(cfg.torch_threads))
    pool = _Pool(cfg, n)
    records: list[dict | None] = [None] * len(eps)
    queue = list(range(len(eps)))
    active: dict[int, tuple[int, dict, int]] = {}     # slot -> (episode index, obs, chunk index)
    done = 0

    def start(slots):
        ops, idx = [], []
        for s in slots:
            if not queue:
                break
            i = queue.pop(0)
            chosen = frame_episodes is None or frame_episodes(eps[i])
            f = frames if (frames and chosen) else 0
            ops.append(("start", s, eps[i], cfg.horizon_for(eps[i].suite), f, bool(video and chosen)))
            idx.append(i)
        for (_, s, *_), i, obs in zip(ops, idx, pool.call(ops)):
            active[s] = (i, obs, 0)

    try:
        start(range(n))
        while active:
            slots = sorted(active)
            obs = _stack([active[s][1] for s in slots])
            texts = [eps[active[s][0]].instruction for s in slots]
            if with_keys:
                keys = [(eps[active[s][0]].key, active[s][2]) for s in slots]
                chunks = policy.act(obs, texts, keys=keys)
            else:
                chunks = policy.act(obs, texts)
            chunks = np.asarray(chunks, dtype=float)
            if chunks.ndim != 3 or chunks.shape[0] != len(slots) or chunks.shape[2] != 7:
                raise ValueError(f"policy.act must return (B={len(slots)}, H, 7) chunks, got {chunks.shape}")
            res = pool.call([("run", s, chunks[j], cfg.n_exec) for j, s in enumerate(slots)])
            freed = []
            for s, (o, rec) in zip(slots, res):
                i, _, c = active[s]
                if o is None:
                    rec.update({k: info.get(k) for k in info})
                    records[i] = rec
                    del active[s]
                    freed.append(s)
                    done += 1
                    bar.update()
                    if progress is not None:
                        progress(done, len(eps))
                else:
                    active[s] = (i, o, c + 1)
            if freed:
                start(freed)
    finally:
        bar.close()
        pool.close()
        if restore_threads is not None:
            import torch
            torch.set_num_threads(restore_threads)
    return records  # type: ignore[return-value]


# ----------------------------------------------------------------------------- records
def records_frame(records: list[dict]):
    """Records -> DataFrame with the columns in RECORD_FIELDS order (extra model keys appended)."""
    import pandas as pd
    rows = [{k: v for k, v in r.items() if not k.startswith("_")} for r in records]
    df = pd.DataFrame(rows)
    cols = [c for c in RECORD_FIELDS if c in df.columns] + [c for c in df.columns if c not in RECORD_FIELDS]
    df = df[cols]
    for c in ("first_success_step", "first_source_success_step", "first_close_step"):
        if c in df.columns:
            df[c] = df[c].astype("Int64")
    return df


def write_records(records: list[dict], path: str | os.PathLike) -> Path:
    """Write records to a parquet file (atomically)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".partial")
    records_frame(records).to_parquet(tmp, engine="pyarrow", index=False)
    os.replace(tmp, path)
    return path


def read_records(path: str | os.PathLike):
    import pandas as pd
    return pd.read_parquet(path, engine="pyarrow")


# ----------------------------------------------------------------------------- filmstrips
def save_filmstrips(policy, episodes: Sequence[Episode], out_dir: str | os.PathLike,
                    episode_ids: Sequence[int] = (0,), n_frames: int = 8, cfg: RolloutConfig | None = None,
                    upscale: int = 2, model_info: dict | None = None, video: bool = False,
                    video_size: int = 256) -> list[Path]:
    """Roll out the episodes whose index is in ``episode_ids`` and save one PNG per episode:
    ``n_frames`` agentview frames evenly spaced over the episode, left to right
    (``<suite>_<task>_<cell>_ep<k>.png``). ``video`` also saves the same rollout's agentview
    frame of every control step as ``<suite>_<task>_<cell>_ep<k>.mp4`` at the control rate,
    upscaled to at least ``video_size`` px (:func:`ectlab.eval.video.write_mp4`). Returns the
    paths (each PNG, then its mp4)."""
    from PIL import Image
    chosen = [e for e in episodes if e.episode in set(episode_ids)]
    recs = evaluate(policy, chosen, cfg, model_info=model_info, frames=n_frames, video=video)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for e, r in zip(chosen, recs):
        strip = np.concatenate(r["_frames"], axis=1)
        if upscale > 1:
            strip = strip.repeat(upscale, 0).repeat(upscale, 1)
        p = out_dir / f"{e.suite}_{e.task}_{e.cell}_ep{e.episode}.png"
        Image.fromarray(strip).save(p)
        paths.append(p)
        if video:
            from .video import write_mp4
            paths.append(write_mp4(p.with_suffix(".mp4"), r["_video"], fps=e.control_hz, min_size=video_size))
    return paths


# ----------------------------------------------------------------------------- policies
class FlowPolicyAdapter:
    """:class:`ectlab.policy.FlowMatchingPolicy` -> the ``act(obs, texts, keys)`` interface.

    Instructions are embedded with the frozen sentence encoder (cached per text), proprio is
    the 14-d concatenation of ``PROPRIO_KEYS``; the flow noise of each row is drawn from a
    generator seeded by (``seed``, episode key, chunk index), so results do not depend on
    how episodes are batched (up to floating-point summation order in the network).
    """

    def __init__(self, policy, embed: Callable[[list[str]], np.ndarray] | None = None,
                 embeddings: dict[str, np.ndarray] | None = None, num_steps: int | None = None, seed: int = 0):
        self.policy = policy
        self.embed = embed
        self.cache: dict[str, np.ndarray] = dict(embeddings or {})
        # a stored embedding table without an encoder is closed: a text it lacks is an error
        # (the workflow embeds every delivered text up front), not a silent model load
        self.closed = embeddings is not None and embed is None
        self.num_steps = num_steps
        self.seed = int(seed)

    def _lang(self, texts: list[str]) -> np.ndarray:
        missing = sorted({t for t in texts if t not in self.cache})
        if missing:
            if self.closed:
                raise KeyError(f"instruction(s) missing from the embeddings table: {missing!r} "
                               "(rerun the embed_instructions rule over these episodes)")
            if self.embed is None:
                from ..language import embed_texts
                self.embed = embed_texts
            for t, e in zip(missing, np.asarray(self.embed(missing), dtype=np.float32)):
                self.cache[t] = e
        return np.stack([self.cache[t] for t in texts])

    def act(self, obs: dict, texts: list[str], keys=None) -> np.ndarray:
        import torch
        from ..policy.config import PROPRIO_KEYS
        cfg = self.policy.cfg
        size = obs["agentview_rgb"].shape[1]
        if size != cfg.image_size:
            raise ValueError(f"policy expects {cfg.image_size}px images, the env renders {size}px; "
                             f"set RolloutConfig.image_size={cfg.image_size}")
        dev = self.policy.device
        b = len(texts)
        batch = {
            "agentview_rgb": torch.as_tensor(obs["agentview_rgb"]).to(dev),
            "eye_in_hand_rgb": torch.as_tensor(obs["eye_in_hand_rgb"]).to(dev),
            "proprio": torch.as_tensor(np.concatenate([obs[k] for k in PROPRIO_KEYS], axis=1),
                                       dtype=torch.float32).to(dev),
            "lang_emb": torch.as_tensor(self._lang(texts)).to(dev),
        }
        noise = torch.empty(b, cfg.horizon, cfg.action_dim)
        for j in range(b):
            g = torch.Generator().manual_seed(derive_seed(self.seed, *(keys[j] if keys else ("row", j))))
            noise[j] = torch.randn(cfg.horizon, cfg.action_dim, generator=g)
        with torch.no_grad():
            a = self.policy.sample_actions(batch, num_steps=self.num_steps, noise=noise)
        return a.float().cpu().numpy()


def load_policy_checked(path: str | os.PathLike, loader: Callable[[Path], Any] | None = None):
    """``loader(path)`` with a clear error: a missing or unreadable checkpoint raises
    :class:`CheckpointError` whose message contains the path. The default loader reads an
    ectlab training checkpoint (``policy.pt``, or a run directory holding one) and wraps it
    in :class:`FlowPolicyAdapter`."""
    p = Path(path)
    if p.is_dir():
        p = p / "policy.pt"
    if not p.exists():
        raise CheckpointError(f"checkpoint not found: {p}")
    if p.stat().st_size == 0:
        raise CheckpointError(f"checkpoint is empty: {p}")
    try:
        return (loader or _default_loader)(p)
    except CheckpointError:
        raise
    except Exception as e:
        raise CheckpointError(f"cannot load checkpoint {p}: {type(e).__name__}: {e}") from e


def _default_loader(path: Path):
    from ..training.train import load_policy
    return FlowPolicyAdapter(load_policy(path))


def evaluate_checkpoint(path: str | os.PathLike, episodes: Sequence[Episode], cfg: RolloutConfig | None = None,
                        model_info: dict | None = None, loader: Callable | None = None) -> list[dict]:
    """Load a checkpoint (:func:`load_policy_checked`) and :func:`evaluate` it."""
    policy = load_policy_checked(path, loader)
    return evaluate(policy, episodes, cfg, model_info=model_info)
