"""Shared flow-matching policy: normalisation, observation tokens, loss and sampling.

Batch dictionary (all tensors on the policy's device; B examples):

=====================  ===================  ==========================================
key                    shape / dtype        meaning
=====================  ===================  ==========================================
``agentview_rgb``      (B, H, W, 3) uint8   third-person camera
``eye_in_hand_rgb``    (B, H, W, 3) uint8   wrist camera
``proprio``            (B, 14) float32      raw ee_pos, ee_quat, gripper_qpos, joint_pos
``lang_emb``           (B, 384) float32     frozen all-MiniLM-L6-v2 instruction embedding
``actions``            (B, Hc, A) float32   raw action chunk (training only), Hc = horizon
``action_mask``        (B, Hc) bool         True for real (non-padded) chunk steps (optional)
=====================  ===================  ==========================================

Subclasses implement ``encode(batch) -> context`` (everything the action model reads
from the observation) and ``velocity(context, a_t, t) -> v``; the context is computed
once per observation and reused across the K Euler steps.
"""
from __future__ import annotations

from typing import Any

import torch
from torch import nn

from . import flow
from .config import PolicyConfig
from .layers import ObservationTokenizer, camera_images, proprio_features
from .normalization import NormStats, Normalizer


class FlowMatchingPolicy(nn.Module):
    """Base class of :class:`~ectlab.policy.prefix.PrefixPolicy` and :class:`~ectlab.policy.cross.CrossPolicy`."""

    def __init__(self, cfg: PolicyConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.normalizer = Normalizer(cfg.action_dim, cfg.proprio_dim)
        self.tokenizer = ObservationTokenizer(cfg)

    # ------------------------------------------------------------------ helpers
    @property
    def device(self) -> torch.device:
        return self.normalizer.action_min.device

    def set_norm_stats(self, stats: NormStats) -> None:
        self.normalizer.set_stats(stats)

    def num_parameters(self) -> int:
        return sum(p.numel() for p in self.parameters())

    def observation_tokens(self, batch: dict) -> torch.Tensor:
        """Observation -> tokens (B, P, D); proprio is z-scored with the stored statistics and
        reduced to ``cfg.proprio_features``."""
        raw = batch["proprio"].float()
        feats = proprio_features(raw, self.normalizer.normalize_proprio(raw), self.cfg.proprio_features)
        return self.tokenizer(camera_images(batch), batch["lang_emb"].float(), feats)

    # ------------------------------------------------------------------ interface
    def encode(self, batch: dict) -> Any:
        raise NotImplementedError

    def velocity(self, context: Any, a_t: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        """context from :meth:`encode`; a_t (B, H, A) normalised noisy actions; t (B,) -> (B, H, A)."""
        raise NotImplementedError

    # ------------------------------------------------------------------ training
    def loss(self, batch: dict, noise: torch.Tensor | None = None, t: torch.Tensor | None = None,
             generator: torch.Generator | None = None) -> torch.Tensor:
        """Per-example flow-matching loss, (B,).

        ``noise`` a0: (B, H, A) and ``t``: (B,) may be supplied (the ECT pair loss shares
        them between the two halves of a pair); missing ones are drawn from ``generator``
        (on CPU, then moved to the device).  Each example's loss is the mean squared
        velocity error over its H x A entries, or over its real steps only when
        ``cfg.mask_padded`` and the batch has ``action_mask``.
        """
        a = self.normalizer.normalize_actions(batch["actions"].float())            # (B, H, A)
        b = a.shape[0]
        if noise is None:
            noise = flow.sample_noise(tuple(a.shape), generator)
        if t is None:
            t = flow.sample_time(b, self.cfg.time_beta_alpha, self.cfg.time_s, generator)
        noise = noise.to(a.device, a.dtype)
        t = t.to(a.device, a.dtype)
        if noise.shape != a.shape or t.shape != (b,):
            raise ValueError(f"noise must be {tuple(a.shape)} and t ({b},); got {tuple(noise.shape)}, {tuple(t.shape)}")
        a_t = flow.interpolate(noise, a, t)
        v = self.velocity(self.encode(batch), a_t, t)
        err = (v - (a - noise)).pow(2)                                             # (B, H, A)
        if self.cfg.mask_padded and "action_mask" in batch:
            m = batch["action_mask"].to(err.dtype)[..., None]                      # (B, H, 1)
            return (err * m).sum((1, 2)) / (m.sum((1, 2)) * err.shape[-1]).clamp_min(1.0)
        return err.mean((1, 2))

    # ------------------------------------------------------------------ inference
    @torch.no_grad()
    def sample_actions(self, batch: dict, num_steps: int | None = None, noise: torch.Tensor | None = None,
                       generator: torch.Generator | None = None, context: Any = None,
                       normalized: bool = False) -> torch.Tensor:
        """Decode an action chunk (B, H, A) with K Euler steps from a0 ~ N(0, I).

        ``context`` replaces :meth:`encode` (e.g. patched prefix KV).  Returns raw
        actions clamped to the data's [min, max] unless ``normalized``.
        """
        if context is None:
            context = self.encode(batch)
        b = batch["lang_emb"].shape[0]
        if noise is None:
            noise = flow.sample_noise((b, self.cfg.horizon, self.cfg.action_dim), generator)
        noise = noise.to(self.device)
        a1 = flow.euler_integrate(lambda a, t: self.velocity(context, a, t), noise,
                                  num_steps or self.cfg.num_inference_steps)
        return a1 if normalized else self.normalizer.unnormalize_actions(a1)
