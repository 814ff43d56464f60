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
from .config import CAMERA_KEYS, PolicyConfig
from .layers import ObservationTokenizer, camera_images, merge_heads, proprio_features, split_heads


def repeat_context(ctx: Any, k: int) -> Any:
    """Tile every tensor of a context (tensor, or nested lists / tuples of tensors, batch
    first) k times along the batch: row ``j * B + i`` is example i (draw-major)."""
    if k == 1:
        return ctx
    if isinstance(ctx, torch.Tensor):
        return ctx.repeat(k, *([1] * (ctx.dim() - 1)))
    if isinstance(ctx, (list, tuple)):
        return type(ctx)(repeat_context(c, k) for c in ctx)
    raise TypeError(f"cannot repeat a context of type {type(ctx).__name__}")


class AuxReadout(nn.Module):
    """Auxiliary head: one learned query attends over the conditioning tokens the action
    model reads (keys / values (B, h, P, d)) and an MLP maps the result to (B, n_out)."""

    def __init__(self, d: int, n_heads: int, n_out: int) -> None:
        super().__init__()
        self.n_heads = n_heads
        self.query = nn.Parameter(torch.randn(1, 1, d) * 0.02)
        self.mlp = nn.Sequential(nn.Linear(d, d), nn.GELU(), nn.Linear(d, n_out))

    def forward(self, k: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
        q = split_heads(self.query.expand(k.shape[0], -1, -1), self.n_heads)          # (B, h, 1, d)
        return self.mlp(merge_heads(torch.nn.functional.scaled_dot_product_attention(q, k, v))[:, 0])
from .normalization import NormStats, Normalizer


class FlowMatchingPolicy(nn.Module):
    """Base class of :class:`~ectlab.policy.prefix.PrefixPolicy` and :class:`~ectlab.policy.cross.CrossPolicy`."""

    def __init__(self, cfg: PolicyConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.normalizer = Normalizer(cfg.action_dim, cfg.proprio_dim)
        self.tokenizer = ObservationTokenizer(cfg)
        self.aux = AuxReadout(cfg.d_model, cfg.n_heads, cfg.aux_dim) if cfg.aux_dim else None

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

    def context_kv(self, context: Any) -> tuple[torch.Tensor, torch.Tensor]:
        """Keys and values (B, h, P, d) of the conditioning the action model reads (the
        auxiliary head's input)."""
        raise NotImplementedError

    def aux_predict(self, context: Any) -> torch.Tensor:
        """The auxiliary head's prediction (B, aux_dim) from an :meth:`encode` context."""
        if self.aux is None:
            raise ValueError("this policy has no auxiliary head (policy.aux_head = 'none')")
        return self.aux(*self.context_kv(context))

    def velocity_fn(self, context: Any):
        """``v(a_t, t)`` for one context, called once per Euler step by :meth:`sample_actions`;
        a subclass may precompute there what does not depend on (a_t, t) (same values)."""
        return lambda a, t: self.velocity(context, a, t)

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
        return self.loss_terms(batch, noise, t, generator)[0]

    def loss_terms(self, batch: dict, noise: torch.Tensor | None = None, t: torch.Tensor | None = None,
                   generator: torch.Generator | None = None, draws: int = 1,
                   aux_target: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor | None]:
        """(per-example flow loss (B,), per-example auxiliary loss (B,) or None).

        ``draws`` = K > 1 encodes the observation once and evaluates the flow loss at K
        (noise, time) draws of each example (``noise`` (K*B, H, A) and ``t`` (K*B,),
        draw-major: row j*B + i is draw j of example i); an example's loss is the mean
        over its K draws.  ``aux_target`` (B, aux_dim), normalised: the auxiliary head's
        squared error, mean over its entries, read from the same context.
        """
        a = self.normalizer.normalize_actions(batch["actions"].float())            # (B, H, A)
        b = a.shape[0]
        k = int(draws)
        if k < 1:
            raise ValueError(f"draws must be >= 1, got {draws}")
        if noise is None:
            noise = flow.sample_noise((k * b, *a.shape[1:]), generator)
        if t is None:
            t = flow.sample_time(k * b, self.cfg.time_beta_alpha, self.cfg.time_s, generator)
        noise = noise.to(a.device, a.dtype)
        t = t.to(a.device, a.dtype)
        if noise.shape != (k * b, *a.shape[1:]) or t.shape != (k * b,):
            raise ValueError(f"noise must be {(k * b, *a.shape[1:])} and t ({k * b},); "
                             f"got {tuple(noise.shape)}, {tuple(t.shape)}")
        context = self.encode(batch)
        ak = a if k == 1 else a.repeat(k, 1, 1)                                    # (K*B, H, A)
        a_t = flow.interpolate(noise, ak, t)
        v = self.velocity(repeat_context(context, k), a_t, t)
        err = (v - (ak - noise)).pow(2)                                            # (K*B, H, A)
        if self.cfg.mask_padded and "action_mask" in batch:
            m = batch["action_mask"].to(err.dtype)[..., None]                      # (B, H, 1)
            m = m if k == 1 else m.repeat(k, 1, 1)
            per = (err * m).sum((1, 2)) / (m.sum((1, 2)) * err.shape[-1]).clamp_min(1.0)
        else:
            per = err.mean((1, 2))
        if k > 1:
            per = per.view(k, b).mean(0)
        aux = None
        if aux_target is not None:
            aux = (self.aux_predict(context) - aux_target.to(a.device, a.dtype)).pow(2).mean(-1)
        return per, aux

    # ------------------------------------------------------------------ inference
    @torch.no_grad()
    def sample_actions(self, batch: dict, num_steps: int | None = None, noise: torch.Tensor | None = None,
                       generator: torch.Generator | None = None, context: Any = None,
                       normalized: bool = False) -> torch.Tensor:
        """Decode an action chunk (B, H, A) with K Euler steps from a0 ~ N(0, I).

        ``context`` replaces :meth:`encode` (e.g. patched prefix KV).  With
        ``cfg.guidance_weight`` w != 1 (and no ``context``), each Euler step uses
        ``v_u + w (v_c - v_u)``, v_u from the same observation with the agent view blanked.
        Returns raw actions clamped to the data's [min, max] unless ``normalized``.
        """
        w = float(self.cfg.guidance_weight)
        guided = w != 1.0 and context is None
        if context is None:
            context = self.encode(batch)
        b = batch["lang_emb"].shape[0]
        if noise is None:
            noise = flow.sample_noise((b, self.cfg.horizon, self.cfg.action_dim), generator)
        noise = noise.to(self.device)
        if guided:      # classifier-free guidance on the agent view (module docstring of ectlab.policy.config)
            blank = dict(batch)
            blank[CAMERA_KEYS[0]] = torch.zeros_like(batch[CAMERA_KEYS[0]])
            uncond = self.encode(blank)

            vel_u, vel_c = self.velocity_fn(uncond), self.velocity_fn(context)

            def vel(a, t):
                vu = vel_u(a, t)
                return vu + w * (vel_c(a, t) - vu)
        else:
            vel = self.velocity_fn(context)
        a1 = flow.euler_integrate(vel, noise, num_steps or self.cfg.num_inference_steps)
        return a1 if normalized else self.normalizer.unnormalize_actions(a1)
