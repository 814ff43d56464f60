"""``prefix`` family: a pi0.5-like prefix transformer with a separate action expert.

Prefix.  The P = 2*G*G + 2 observation tokens (image grids, language, proprio; see
:class:`~ectlab.policy.layers.ObservationTokenizer`) pass through L bidirectional
transformer layers.  Layer l exposes its keys and values ``K_l, V_l`` (B, h, P, d),
computed from the layer's (LayerNormed) input -- the "prefix KV cache".  The last layer
only computes K/V (its output would be unused), as in pi0/pi0.5.

Action expert.  L layers (one per prefix layer) over H action tokens.  Each action
token is ``MLP([W a_t^i ; phi(t)])`` (pi0's action-time MLP: the noisy action of step
i fused with the sine-cosine time embedding) plus a learned position embedding.  In
expert layer l the action tokens' queries attend jointly to ``[K_l ; k_l]`` and
``[V_l ; v_l]`` -- the prefix cache of layer l followed by the action tokens' own
keys/values -- exactly pi0's block-causal attention (prefix tokens never attend to
actions, actions see the whole prefix and each other).  Because the prefix does not
depend on (a_t, t), its cache is computed once per observation and reused across the
K Euler steps, and can be replaced for patching experiments:

    kv = policy.prefix_kv(batch)                       # list of L (K, V)
    v  = policy(batch, a_t, t, prefix_kv=kv_other)     # velocity with a replaced cache
    a  = policy.sample_actions(batch, context=kv_other)
"""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from .base import FlowMatchingPolicy
from .config import PolicyConfig
from .layers import MLP, TransformerBlock, merge_heads, sinusoidal_embedding, split_heads

PrefixKV = list[tuple[torch.Tensor, torch.Tensor]]   # L x (K (B, h, P, d), V (B, h, P, d))


class ExpertBlock(nn.Module):
    """Action-expert layer: (B, H, D) action tokens + prefix (K, V) of one layer -> (B, H, D)."""

    def __init__(self, d: int, n_heads: int, mlp_hidden: int) -> None:
        super().__init__()
        self.n_heads = n_heads
        self.norm1 = nn.LayerNorm(d)
        self.qkv = nn.Linear(d, 3 * d)
        self.out = nn.Linear(d, d)
        self.norm2 = nn.LayerNorm(d)
        self.mlp = MLP(d, mlp_hidden)

    def forward(self, y: torch.Tensor, pk: torch.Tensor, pv: torch.Tensor) -> torch.Tensor:
        q, k, v = (split_heads(z, self.n_heads) for z in self.qkv(self.norm1(y)).chunk(3, dim=-1))
        k = torch.cat([pk, k], dim=2)                                   # (B, h, P + H, d)
        v = torch.cat([pv, v], dim=2)
        y = y + self.out(merge_heads(F.scaled_dot_product_attention(q, k, v)))
        return y + self.mlp(self.norm2(y))


class PrefixPolicy(FlowMatchingPolicy):
    """pi0.5-like flow-matching policy (see module docstring)."""

    def __init__(self, cfg: PolicyConfig) -> None:
        super().__init__(cfg)
        if cfg.n_action_layers != cfg.n_prefix_layers:
            raise ValueError("the prefix family pairs expert layer l with prefix layer l: "
                             "n_action_layers must equal n_prefix_layers")
        d, hidden, L = cfg.d_model, int(cfg.mlp_ratio * cfg.d_model), cfg.n_prefix_layers
        self.prefix_layers = nn.ModuleList(
            [TransformerBlock(d, cfg.n_heads, hidden, kv_only=(i == L - 1)) for i in range(L)])
        self.action_in = nn.Linear(cfg.action_dim, d)
        self.action_time_mlp = nn.Sequential(nn.Linear(2 * d, d), nn.SiLU(), nn.Linear(d, d))
        self.action_pos = nn.Parameter(torch.randn(cfg.horizon, d) * 0.02)
        self.expert_layers = nn.ModuleList([ExpertBlock(d, cfg.n_heads, hidden) for _ in range(L)])
        self.final_norm = nn.LayerNorm(d)
        self.action_out = nn.Linear(d, cfg.action_dim)

    def prefix_kv(self, batch: dict) -> PrefixKV:
        """Per-layer prefix cache: a list of L tuples (K_l, V_l), each (B, h, P, d)."""
        x = self.observation_tokens(batch)                              # (B, P, D)
        kv: PrefixKV = []
        for layer in self.prefix_layers:
            x_next, k, v = layer(x)
            kv.append((k, v))
            x = x_next if x_next is not None else x
        return kv

    encode = prefix_kv

    def context_kv(self, prefix_kv: PrefixKV) -> tuple[torch.Tensor, torch.Tensor]:
        """The final prefix layer's cache (K, V), each (B, h, P, d): what the last expert layer reads."""
        return prefix_kv[-1]

    def velocity(self, prefix_kv: PrefixKV, a_t: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        """prefix_kv: L x (K, V) (B, h, P, d); a_t: (B, H, A); t: (B,) -> velocity (B, H, A)."""
        if len(prefix_kv) != len(self.expert_layers):
            raise ValueError(f"expected {len(self.expert_layers)} prefix (K, V) pairs, got {len(prefix_kv)}")
        h = a_t.shape[1]
        te = sinusoidal_embedding(t, self.cfg.d_model).to(a_t.dtype)    # (B, D)
        y = torch.cat([self.action_in(a_t), te[:, None].expand(-1, h, -1)], dim=-1)   # (B, H, 2D)
        y = self.action_time_mlp(y) + self.action_pos[:h]               # (B, H, D)
        for layer, (pk, pv) in zip(self.expert_layers, prefix_kv):
            y = layer(y, pk, pv)
        return self.action_out(self.final_norm(y))                      # (B, H, A)

    def forward(self, batch: dict, a_t: torch.Tensor, t: torch.Tensor,
                prefix_kv: PrefixKV | None = None) -> torch.Tensor:
        """Velocity (B, H, A) for a_t (B, H, A), t (B,); ``prefix_kv`` replaces the batch's own cache."""
        return self.velocity(self.prefix_kv(batch) if prefix_kv is None else prefix_kv, a_t, t)
