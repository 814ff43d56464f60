"""``cross`` family: a GR00T-like backbone feature sequence read by a DiT action head.

Backbone.  The same P observation tokens as the prefix family (shared tokenizer:
vision encoder, language and proprio projections) pass through L full bidirectional
transformer layers and a final LayerNorm, giving the feature sequence
``F = features(batch)`` of shape (B, P, D) -- the analogue of GR00T's VLM embeddings.

Action head (DiT).  H action tokens (``W a_t^i`` + learned position) pass through
``n_action_layers`` DiT blocks.  Each block: adaLN-Zero-modulated self-attention over
the action tokens, cross-attention from the action tokens (queries) to F (keys/values,
projected per block), and an adaLN-Zero-modulated MLP.  The adaLN shift/scale/gate come
from the flow time embedding ``c = MLP(phi(t))`` (B, D) and are zero-initialised, so
each block starts as identity plus cross-attention.  A final adaLN LayerNorm and linear
layer map to velocities (B, H, A).

    feats = policy.features(batch)                      # (B, P, D)
    v = policy(batch, a_t, t, features=feats_other)     # velocity with replaced features
"""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from .base import FlowMatchingPolicy
from .config import PolicyConfig
from .layers import MLP, TransformerBlock, merge_heads, sinusoidal_embedding, split_heads


def _modulate(x: torch.Tensor, shift: torch.Tensor, scale: torch.Tensor) -> torch.Tensor:
    """x (B, N, D), shift/scale (B, D) -> x * (1 + scale) + shift."""
    return x * (1 + scale[:, None]) + shift[:, None]


class DiTBlock(nn.Module):
    """(B, H, D) action tokens, features (B, P, D), time conditioning c (B, D) -> (B, H, D)."""

    def __init__(self, d: int, n_heads: int, mlp_hidden: int) -> None:
        super().__init__()
        self.n_heads = n_heads
        self.ada = nn.Linear(d, 6 * d)
        nn.init.zeros_(self.ada.weight)
        nn.init.zeros_(self.ada.bias)
        self.norm1 = nn.LayerNorm(d, elementwise_affine=False)
        self.qkv = nn.Linear(d, 3 * d)
        self.self_out = nn.Linear(d, d)
        self.norm_x = nn.LayerNorm(d)
        self.cross_q = nn.Linear(d, d)
        self.cross_kv = nn.Linear(d, 2 * d)
        self.cross_out = nn.Linear(d, d)
        self.norm2 = nn.LayerNorm(d, elementwise_affine=False)
        self.mlp = MLP(d, mlp_hidden)

    def feature_kv(self, feats: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The cross-attention keys and values of ``feats`` (B, P, D), each (B, h, P, d): they do
        not depend on (a_t, t), so sampling computes them once per observation."""
        k, v = (split_heads(z, self.n_heads) for z in self.cross_kv(feats).chunk(2, -1))
        return k, v

    def forward(self, x: torch.Tensor, feats: torch.Tensor, c: torch.Tensor,
                kv: tuple[torch.Tensor, torch.Tensor] | None = None) -> torch.Tensor:
        """``kv``: :meth:`feature_kv` of ``feats``, when already computed (same values)."""
        sh1, sc1, g1, sh2, sc2, g2 = self.ada(F.silu(c)).chunk(6, dim=-1)          # each (B, D)
        q, k, v = (split_heads(z, self.n_heads) for z in self.qkv(_modulate(self.norm1(x), sh1, sc1)).chunk(3, -1))
        x = x + g1[:, None] * self.self_out(merge_heads(F.scaled_dot_product_attention(q, k, v)))
        q = split_heads(self.cross_q(self.norm_x(x)), self.n_heads)                 # (B, h, H, d)
        k, v = self.feature_kv(feats) if kv is None else kv                          # (B, h, P, d)
        x = x + self.cross_out(merge_heads(F.scaled_dot_product_attention(q, k, v)))
        return x + g2[:, None] * self.mlp(_modulate(self.norm2(x), sh2, sc2))


class CrossPolicy(FlowMatchingPolicy):
    """GR00T-like flow-matching policy (see module docstring)."""

    def __init__(self, cfg: PolicyConfig) -> None:
        super().__init__(cfg)
        d, hidden = cfg.d_model, int(cfg.mlp_ratio * cfg.d_model)
        self.backbone = nn.ModuleList([TransformerBlock(d, cfg.n_heads, hidden) for _ in range(cfg.n_prefix_layers)])
        self.backbone_norm = nn.LayerNorm(d)
        self.time_mlp = nn.Sequential(nn.Linear(d, d), nn.SiLU(), nn.Linear(d, d))
        self.action_in = nn.Linear(cfg.action_dim, d)
        self.action_pos = nn.Parameter(torch.randn(cfg.horizon, d) * 0.02)
        self.blocks = nn.ModuleList([DiTBlock(d, cfg.n_heads, hidden) for _ in range(cfg.n_action_layers)])
        self.final_ada = nn.Linear(d, 2 * d)
        nn.init.zeros_(self.final_ada.weight)
        nn.init.zeros_(self.final_ada.bias)
        self.final_norm = nn.LayerNorm(d, elementwise_affine=False)
        self.action_out = nn.Linear(d, cfg.action_dim)

    def features(self, batch: dict) -> torch.Tensor:
        """The feature sequence the action head reads, (B, P, D)."""
        x = self.observation_tokens(batch)
        for layer in self.backbone:
            x, _, _ = layer(x)
        return self.backbone_norm(x)

    encode = features

    def context_kv(self, features: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The feature sequence (B, P, D) split into heads as both keys and values (B, h, P, d)."""
        kv = split_heads(features, self.cfg.n_heads)
        return kv, kv

    def velocity(self, features: torch.Tensor, a_t: torch.Tensor, t: torch.Tensor,
                 feature_kv: list | None = None) -> torch.Tensor:
        """features (B, P, D); a_t (B, H, A); t (B,) -> velocity (B, H, A). ``feature_kv``: the
        blocks' :meth:`DiTBlock.feature_kv` of ``features``, precomputed (:meth:`velocity_fn`)."""
        h = a_t.shape[1]
        c = self.time_mlp(sinusoidal_embedding(t, self.cfg.d_model).to(a_t.dtype))     # (B, D)
        x = self.action_in(a_t) + self.action_pos[:h]                                   # (B, H, D)
        for i, blk in enumerate(self.blocks):
            x = blk(x, features, c, None if feature_kv is None else feature_kv[i])
        shift, scale = self.final_ada(F.silu(c)).chunk(2, dim=-1)
        return self.action_out(_modulate(self.final_norm(x), shift, scale))

    def velocity_fn(self, features: torch.Tensor):
        """``v(a_t, t)`` for one feature sequence, the blocks' cross-attention keys and values
        computed once and reused by every Euler step (bit-identical to :meth:`velocity`)."""
        kv = [blk.feature_kv(features) for blk in self.blocks]
        return lambda a, t: self.velocity(features, a, t, feature_kv=kv)

    def forward(self, batch: dict, a_t: torch.Tensor, t: torch.Tensor,
                features: torch.Tensor | None = None) -> torch.Tensor:
        """Velocity (B, H, A); ``features`` (B, P, D) replaces the batch's own feature sequence."""
        return self.velocity(self.features(batch) if features is None else features, a_t, t)
