"""The policy adapter and checkpoint loading for evaluation: :class:`FlowPolicyAdapter`
wraps an :class:`ectlab.policy.FlowMatchingPolicy` in the ``act(obs, texts, keys)``
interface of :func:`ectlab.eval.rollout.evaluate`; :func:`load_policy_checked` loads a
checkpoint with a clear error (:class:`CheckpointError`, naming the path)."""
from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Callable

import numpy as np

from ..seeding import derive_seed


class CheckpointError(RuntimeError):
    """A checkpoint is missing or cannot be loaded (the message names its path)."""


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
                from ..language.embeddings import embed_texts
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
        with torch.inference_mode():     # no autograd bookkeeping at all (no_grad still tracks versions)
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
    from ..training.checkpoint import load_policy
    return FlowPolicyAdapter(load_policy(path))
