"""Lockstep vectorized evaluation (:func:`evaluate`): every active env needs a new chunk at
the same moment, so one batched ``act`` call serves them all; :func:`evaluate_checkpoint`
loads a checkpoint first (:func:`ectlab.eval.policy_adapter.load_policy_checked`)."""
from __future__ import annotations

import inspect
import os
from typing import Callable, Sequence

import numpy as np

from ...run.job import fault_hold
from ...run.progress import Progress
from ..cells import Episode
from ..policy_adapter import load_policy_checked
from .config import RolloutConfig
from .pool import RunnerPool
from .records import MODEL_FIELDS

OBS_KEYS = ("agentview_rgb", "eye_in_hand_rgb", "ee_pos", "ee_quat", "gripper_qpos", "joint_pos")
ACTION_DIM = 7


class PolicyActionError(ValueError):
    """A policy returned actions the rollout cannot execute: not (B, H, 7) chunks with H >= 1,
    not numeric, or with a NaN / inf value.  The message names the policy, the episode
    (``suite/task/cell/episode``) and the step (the chunk index and the policy step at which
    the chunk would have been executed).  The rollout stops at the first such chunk and
    :func:`evaluate` returns no records, so no partial run is written as if complete."""


def _policy_name(policy, info: dict) -> str:
    """``<class> (arch/method/s<scale>/seed<seed>)`` (the model fields that are set)."""
    desc = _progress_desc(info).removeprefix("evaluate").strip()
    return type(policy).__name__ + (f" ({desc})" if desc else "")


def check_chunks(chunks, policy_name: str, where: list[str]) -> np.ndarray:
    """``chunks`` as float64 (B, H, 7) for the B rows described by ``where`` (one
    ``"episode <key>, chunk <c> (policy step <t>)"`` each), or :class:`PolicyActionError`:
    a wrong shape names the batch's first episode, a non-finite value the first row holding one."""
    b = len(where)
    try:
        a = np.asarray(chunks, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise PolicyActionError(f"policy {policy_name} at {where[0]}: act() returned {type(chunks).__name__}, "
                                f"not a numeric array ({e}); expected (B={b}, H, {ACTION_DIM}) action chunks") from None
    if a.ndim != 3 or a.shape[0] != b or a.shape[1] < 1 or a.shape[2] != ACTION_DIM:
        raise PolicyActionError(f"policy {policy_name} at {where[0]}" + (f" (batch of {b})" if b > 1 else "")
                                + f": act() returned actions of shape {a.shape}, expected (B={b}, H>=1, "
                                f"{ACTION_DIM}) chunks ({ACTION_DIM}: 6-d end-effector delta + gripper)")
    bad = ~np.isfinite(a)
    if bad.any():
        j, h, d = (int(v) for v in np.argwhere(bad)[0])
        raise PolicyActionError(f"policy {policy_name} at {where[j]}: non-finite action value {float(a[j, h, d])} "
                                f"(chunk row {h}, action dimension {d}); the rollout is stopped")
    return a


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
    stderr (:mod:`ectlab.run.progress`) counts them too.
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
    pool = RunnerPool(cfg, n)
    records: list[dict | None] = [None] * len(eps)
    queue = list(range(len(eps)))
    active: dict[int, tuple[int, dict, int, int]] = {}   # slot -> (episode index, obs, chunk index, policy steps)
    name = _policy_name(policy, info)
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
            active[s] = (i, obs, 0, 0)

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
            chunks = check_chunks(chunks, name, [f"episode {eps[active[s][0]].key}, chunk {active[s][2]} "
                                                 f"(policy step {active[s][3]})" for s in slots])
            res = pool.call([("run", s, chunks[j], cfg.n_exec) for j, s in enumerate(slots)])
            ran = min(chunks.shape[1], max(1, cfg.n_exec))
            freed = []
            for s, (o, rec) in zip(slots, res):
                i, _, c, t = active[s]
                if o is None:
                    rec.update({k: info.get(k) for k in info})
                    records[i] = rec
                    del active[s]
                    freed.append(s)
                    done += 1
                    bar.update()
                    if done == 1:
                        fault_hold("evaluate_episode", f"1 of {len(eps)} episodes rolled out, no record written")
                    if progress is not None:
                        progress(done, len(eps))
                else:
                    active[s] = (i, o, c + 1, t + ran)
            if freed:
                start(freed)
    finally:
        bar.close()
        pool.close()
        if restore_threads is not None:
            import torch
            torch.set_num_threads(restore_threads)
    return records  # type: ignore[return-value]


def evaluate_checkpoint(path: str | os.PathLike, episodes: Sequence[Episode], cfg: RolloutConfig | None = None,
                        model_info: dict | None = None, loader: Callable | None = None) -> list[dict]:
    """Load a checkpoint (:func:`load_policy_checked`) and :func:`evaluate` it."""
    policy = load_policy_checked(path, loader)
    return evaluate(policy, episodes, cfg, model_info=model_info)
