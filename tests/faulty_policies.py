"""Policies that go wrong on purpose, importable by ``python -m ectlab.eval.external
--policy faulty_policies:<factory>`` (tests put this directory on PYTHONPATH).

Each holds the arm still (zero end-effector delta, gripper open) until chunk
``bad_chunk`` of the episode ``bad_episode`` (every episode if None), where it returns the
fault instead: a NaN or inf value, or chunks of the wrong shape."""
from __future__ import annotations

import numpy as np


class FaultyPolicy:
    def __init__(self, fault: str = "nan", bad_chunk: int = 0, bad_episode: str | None = None, horizon: int = 4,
                 dim: int = 2):
        if fault not in ("nan", "inf", "action_dim", "batch", "no_horizon"):
            raise ValueError(f"unknown fault {fault!r}")
        self.fault, self.bad_chunk, self.bad_episode = fault, int(bad_chunk), bad_episode
        self.horizon, self.dim = int(horizon), int(dim)

    def act(self, obs, texts, keys=None):
        b = len(texts)
        out = np.zeros((b, self.horizon, 7))
        out[..., 6] = -1.0
        rows = [j for j, (ep, c) in enumerate(keys)
                if c == self.bad_chunk and self.bad_episode in (None, ep)]
        if not rows:
            return out
        if self.fault == "nan":
            out[rows, 1, self.dim] = np.nan
        elif self.fault == "inf":
            out[rows, 1, self.dim] = np.inf
        elif self.fault == "action_dim":
            return out[..., :6]                   # a 6-d action (the gripper forgotten)
        elif self.fault == "batch":
            return out[:-1] if b > 1 else out[:, None]   # one chunk too few (or an extra axis)
        elif self.fault == "no_horizon":
            return out[:, :0]                     # an empty chunk
        return out


def faulty_policy(**kw) -> FaultyPolicy:
    return FaultyPolicy(**kw)


class KillerPolicy:
    """Holds the arm still for ``after`` calls of ``act``, then kills its own process with
    SIGKILL inside the next one: a served policy whose server dies mid-episode (no close
    frame, no traceback), as an out-of-memory kill or a crashed GPU driver would leave it."""

    def __init__(self, after: int = 2, horizon: int = 4):
        self.after, self.horizon, self.calls = int(after), int(horizon), 0

    def act(self, obs, texts, keys=None):
        import os
        import signal
        self.calls += 1
        if self.calls > self.after:
            os.kill(os.getpid(), signal.SIGKILL)
        out = np.zeros((len(texts), self.horizon, 7))
        out[..., 6] = -1.0
        return out


def killer_policy(**kw) -> KillerPolicy:
    return KillerPolicy(**kw)
