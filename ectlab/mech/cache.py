"""The representation the action model reads from an observation, and surgery on it.

A policy's *context* is what :meth:`~ectlab.policy.FlowMatchingPolicy.encode` returns and
what ``sample_actions(batch, context=...)`` decodes from; it depends on the observation
and the instruction only, never on the noisy actions or the flow time:

* ``prefix`` family: the prefix K/V cache, a list of L tuples ``(K_l, V_l)``, each
  (B, h, P, d) -- the keys and values of prefix layer l that expert layer l attends to;
* ``cross`` family: the backbone feature sequence F, (B, P, D), that every DiT block of
  the action head cross-attends to.

:func:`encode_states` recomputes the context together with what the readout's robustness
variants read (every layer's K/V and the last hidden state) in one pass, exactly as
``encode`` does (tested with ``torch.equal``).  Row surgery (:func:`select_rows`,
:func:`concat_rows`, :func:`replace_rows`) moves single examples' contexts between
batches; :func:`patch_layers` replaces chosen prefix layers only (the paper's
"final-layer" vs "all-layer" patches).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping, Sequence, Union

import numpy as np
import torch

Context = Union[torch.Tensor, list]   # cross: (B, P, D); prefix: L x (K (B, h, P, d), V (B, h, P, d))


def policy_family(policy) -> str:
    """``"prefix"`` or ``"cross"`` (the policy config's ``arch``)."""
    arch = policy.cfg.arch
    if arch not in ("prefix", "cross"):
        raise ValueError(f"unknown policy family {arch!r}")
    return arch


def observation_batch(policy, obs: Mapping[str, np.ndarray], lang: np.ndarray) -> dict:
    """Env observations stacked over B rows -> the policy's batch dictionary.

    ``obs``: ``agentview_rgb`` / ``eye_in_hand_rgb`` (B, S, S, 3) uint8 and the proprio keys
    ``ee_pos`` (B, 3), ``ee_quat`` (B, 4), ``gripper_qpos`` (B, 1), ``joint_pos`` (B, 6);
    ``lang``: (B, 384) instruction embeddings.  Built exactly as
    :class:`ectlab.eval.rollout.FlowPolicyAdapter` builds it for a rollout (tested), so a
    context computed here equals the one the policy computes in a rollout.
    """
    from ..policy.config import PROPRIO_KEYS
    cfg = policy.cfg
    size = obs["agentview_rgb"].shape[1]
    if size != cfg.image_size:
        raise ValueError(f"policy expects {cfg.image_size}px images, the observations are {size}px")
    lang = np.asarray(lang, dtype=np.float32)
    if lang.ndim != 2 or lang.shape[0] != obs["agentview_rgb"].shape[0]:
        raise ValueError(f"lang must be (B={obs['agentview_rgb'].shape[0]}, 384), got {lang.shape}")
    dev = policy.device
    return {
        "agentview_rgb": torch.as_tensor(obs["agentview_rgb"]).to(dev),
        "eye_in_hand_rgb": torch.as_tensor(obs["eye_in_hand_rgb"]).to(dev),
        "proprio": torch.as_tensor(np.concatenate([obs[k] for k in PROPRIO_KEYS], axis=1),
                                   dtype=torch.float32).to(dev),
        "lang_emb": torch.as_tensor(lang).to(dev),
    }


def stack_observations(obs_list: Sequence[Mapping[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """Single env observations -> stacked (B, ...) arrays of the observation keys."""
    from ..eval.rollout import OBS_KEYS
    if not obs_list:
        raise ValueError("no observations to stack")
    return {k: np.stack([o[k] for o in obs_list]) for k in OBS_KEYS}


@dataclass
class EncoderStates:
    """One pass of the observation encoder.

    ``context``: what ``policy.encode`` returns (see module docstring); ``layer_kv``: every
    encoder layer's (K, V), each (B, h, P, d) (prefix: the cache itself; cross: the backbone
    layers' self-attention keys/values); ``hidden``: the last hidden state (B, P, D) (prefix:
    the input of the final, K/V-only prefix layer; cross: the last backbone layer's output
    before the final LayerNorm)."""
    context: Context
    layer_kv: list
    hidden: torch.Tensor


@torch.no_grad()
def encode_states(policy, batch: dict) -> EncoderStates:
    """The context and the readout variants' states of ``batch`` (B rows), in one pass."""
    x = policy.observation_tokens(batch)                                  # (B, P, D)
    kv = []
    if policy_family(policy) == "prefix":
        hidden = x
        for layer in policy.prefix_layers:
            hidden = x
            x_next, k, v = layer(x)
            kv.append((k, v))
            x = x_next if x_next is not None else x
        return EncoderStates(kv, kv, hidden)
    for layer in policy.backbone:
        x, k, v = layer(x)
        kv.append((k, v))
    return EncoderStates(policy.backbone_norm(x), kv, x)


def context_rows(ctx: Context) -> int:
    """B, the number of examples in a context."""
    return int(ctx.shape[0]) if isinstance(ctx, torch.Tensor) else int(ctx[0][0].shape[0])


def select_rows(ctx: Context, rows: Sequence[int]) -> Context:
    """The context of the given rows (in that order)."""
    idx = torch.as_tensor(list(rows), dtype=torch.long)
    if isinstance(ctx, torch.Tensor):
        return ctx.index_select(0, idx.to(ctx.device))
    return [(k.index_select(0, idx.to(k.device)), v.index_select(0, idx.to(v.device))) for k, v in ctx]


def concat_rows(ctxs: Sequence[Context]) -> Context:
    """Concatenate contexts along the batch dimension (all of one family and shape)."""
    if not ctxs:
        raise ValueError("no contexts to concatenate")
    if isinstance(ctxs[0], torch.Tensor):
        return torch.cat(list(ctxs), 0)
    n = len(ctxs[0])
    if any(len(c) != n for c in ctxs):
        raise ValueError("contexts have different numbers of layers")
    return [(torch.cat([c[l][0] for c in ctxs], 0), torch.cat([c[l][1] for c in ctxs], 0)) for l in range(n)]


def replace_rows(ctx: Context, rows: Mapping[int, Context]) -> Context:
    """``ctx`` with row j replaced by ``rows[j]`` (a one-row context) for every j given."""
    b = context_rows(ctx)
    for j, r in rows.items():
        if not 0 <= j < b:
            raise IndexError(f"row {j} outside a batch of {b}")
        if context_rows(r) != 1:
            raise ValueError(f"replacement for row {j} must hold one row, has {context_rows(r)}")
    if not rows:
        return ctx
    parts = [rows[j] if j in rows else select_rows(ctx, [j]) for j in range(b)]
    return concat_rows(parts)


def patch_layers(ctx: Context, other: Context, layers: str | Sequence[int] = "all") -> Context:
    """``ctx`` with the chosen layers taken from ``other`` (same batch size).

    ``layers``: ``"all"``, ``"final"`` (the last prefix layer) or layer indices.  The cross
    family's context is one feature sequence, so only ``"all"`` applies to it."""
    if context_rows(ctx) != context_rows(other):
        raise ValueError(f"contexts have {context_rows(ctx)} and {context_rows(other)} rows")
    if isinstance(ctx, torch.Tensor):
        if layers != "all":
            raise ValueError("the cross family's feature sequence has no layers to patch separately; use 'all'")
        return other
    n = len(ctx)
    chosen = (set(range(n)) if layers == "all" else {n - 1} if layers == "final" else {int(i) for i in layers})
    if not chosen <= set(range(n)):
        raise ValueError(f"layers {sorted(chosen)} outside 0..{n - 1}")
    return [other[l] if l in chosen else ctx[l] for l in range(n)]


def patch_scopes(policy) -> tuple[str, ...]:
    """The patch scopes a family supports: prefix ``("final", "all")``, cross ``("all",)``."""
    return ("final", "all") if policy_family(policy) == "prefix" else ("all",)
