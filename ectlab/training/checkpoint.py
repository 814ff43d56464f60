"""Checkpoints: ``policy.pt`` written by :func:`save_checkpoint`, read by
:func:`load_checkpoint` / :func:`load_policy`, and the RNG state they carry.

A checkpoint is a dict of tensors and builtin values only (loadable with
``weights_only=True``): ``format``, ``model``, ``ema`` (or None), ``optimizer``,
``scheduler``, ``step``, ``rng`` (:func:`rng_state`), ``norm_stats``, ``config``,
``policy_config``, ``extra`` and ``inputs``.  The training loop
(:mod:`ectlab.training.train`) and the RL loop (:mod:`ectlab.rl.loop`) write it; evaluation,
mech, the layout and recipe studies and the server load policies from it.
"""
from __future__ import annotations

import os
import pickle
import random
import zipfile
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import torch

from ..io.atomic import atomic_path
from ..policy import FlowMatchingPolicy, PolicyConfig, make_policy

if TYPE_CHECKING:                       # pragma: no cover
    from .config import TrainConfig


def rng_state(gen: torch.Generator, sampler) -> dict:
    """Every random stream of a training run: the batch sampler's, the noise / time /
    augmentation generator ``gen``, torch (CPU, CUDA), numpy's and Python's global ones."""
    np_state = np.random.get_state()
    return {
        "sampler": sampler.state_dict(),
        "generator": gen.get_state(),
        "torch": torch.get_rng_state(),
        "cuda": torch.cuda.get_rng_state_all() if torch.cuda.is_available() else [],
        "numpy": [np_state[0], np_state[1].tolist(), int(np_state[2]), int(np_state[3]), float(np_state[4])],
        "python": random.getstate(),
    }


def set_rng_state(state: dict, gen: torch.Generator, sampler) -> None:
    """Restore what :func:`rng_state` saved."""
    sampler.load_state_dict(state["sampler"])
    gen.set_state(state["generator"])
    torch.set_rng_state(state["torch"])
    if state.get("cuda") and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])
    n = state["numpy"]
    np.random.set_state((n[0], np.asarray(n[1], dtype=np.uint32), n[2], n[3], n[4]))
    random.setstate(_tuplify(state["python"]))


def _tuplify(x):
    return tuple(_tuplify(v) for v in x) if isinstance(x, (list, tuple)) else x


def save_checkpoint(path: str | os.PathLike, *, policy: FlowMatchingPolicy, ema,
                    optimizer: torch.optim.Optimizer, scheduler, step: int, rng: dict, cfg: "TrainConfig",
                    extra: dict | None = None, inputs: dict[str, str] | None = None) -> None:
    """Write ``policy.pt`` atomically (``ema``: an :class:`ectlab.training.train.EMA` or
    None): a dict with keys ``model``, ``ema`` (or None),
    ``optimizer``, ``scheduler``, ``step``, ``rng``, ``norm_stats``, ``config``,
    ``policy_config``, ``format``, ``extra`` and ``inputs`` (content digests of the input
    files, :func:`ectlab.training.train.input_digests`).  Loadable with ``weights_only=True``."""
    ckpt = {
        "format": "ectlab.policy/1",
        "model": policy.state_dict(),
        "ema": None if ema is None else _owned(ema.state_dict()),
        "optimizer": _owned(optimizer.state_dict()),
        "scheduler": scheduler.state_dict(),
        "step": int(step),
        "rng": rng,
        "norm_stats": policy.normalizer.get_stats().to_dict(),
        "config": cfg.to_dict(),
        "policy_config": cfg.policy.to_dict(),
        "extra": extra or {},
        "inputs": dict(inputs or {}),
    }
    with atomic_path(Path(path)) as tmp:
        torch.save(ckpt, tmp)


def _owned(obj):
    """``obj`` with every tensor cloned: the optimiser's and EMA's state tensors are views
    into :class:`~ectlab.training.flat_update.FlatUpdate`'s flat buffers, and a checkpoint
    stores each tensor on its own (as it did before the flat update)."""
    if isinstance(obj, torch.Tensor):
        return obj.detach().clone()
    if isinstance(obj, dict):
        return {k: _owned(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_owned(v) for v in obj]
    return obj


class CheckpointError(RuntimeError):
    """A ``policy.pt`` that cannot be read back (truncated, corrupt, or not a checkpoint)."""


def load_checkpoint(path: str | os.PathLike, map_location: str | torch.device = "cpu") -> dict:
    """The checkpoint dict at ``path``; :class:`CheckpointError` naming the path if the file is
    truncated or corrupt (torch's own message is an unpickling or zip error without it), or
    holds something other than an ectlab checkpoint.  A missing file raises FileNotFoundError."""
    if not Path(path).exists():
        raise FileNotFoundError(f"checkpoint {os.fspath(path)} does not exist")
    try:
        ckpt = torch.load(path, map_location=map_location, weights_only=True)
    except (RuntimeError, EOFError, ValueError, OSError, pickle.UnpicklingError, zipfile.BadZipFile) as exc:
        raise CheckpointError(f"checkpoint {os.fspath(path)} is unreadable (truncated or corrupt?): "
                              f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}") from exc
    if not isinstance(ckpt, dict) or "policy_config" not in ckpt or "model" not in ckpt:
        raise CheckpointError(f"checkpoint {os.fspath(path)} is not an ectlab policy checkpoint "
                              f"(no 'model' / 'policy_config' entries)")
    return ckpt


def load_policy(path: str | os.PathLike, use_ema: bool = True, device: str | torch.device = "cpu") -> FlowMatchingPolicy:
    """Policy from a ``policy.pt`` (EMA weights when present and ``use_ema``), in eval mode."""
    ckpt = load_checkpoint(path)
    policy = make_policy(PolicyConfig.from_dict(ckpt["policy_config"]))
    state = ckpt["ema"] if (use_ema and ckpt.get("ema") is not None) else ckpt["model"]
    policy.load_state_dict(state)
    return policy.to(device).eval()
