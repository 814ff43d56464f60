"""Training objectives.

``standard_loss``: mean of the per-example flow-matching losses over the batch
(used by ``standard`` and ``ect_data``).

``ect_pair_loss`` (paper Eq. ect_pair_loss): the batch holds P = B/2 pairs, rows i and
i + P.  One noise chunk a0 (P, H, A) and one flow time t (P,) are drawn per pair and
shared by both halves (paper App. F: "the two halves of a pair also share the
flow-matching noise sample and flow time"; image augmentations are independent, drawn
in the data pipeline).  The loss is the mean over pairs of
``L(s, l, a) + L(s', l, a')`` -- a plain sum of the two standard per-example losses,
with no auxiliary term.  It is therefore numerically 2x the batch mean of the
per-example losses; ``example_loss`` reports that mean for comparison with the
independent-sampling regimes.
"""
from __future__ import annotations

from typing import NamedTuple

import torch

from ..policy import flow
from ..policy.base import FlowMatchingPolicy


class LossOutput(NamedTuple):
    loss: torch.Tensor          # () objective that is back-propagated
    per_example: torch.Tensor   # (B,) per-example flow-matching losses
    noise: torch.Tensor         # (K*B, H, A) a0 used for every example and draw (draw-major)
    t: torch.Tensor             # (K*B,) flow time used for every example and draw
    aux: torch.Tensor | None = None   # () mean auxiliary-head loss (unweighted), None without one

    @property
    def example_loss(self) -> torch.Tensor:
        """() mean per-example loss (comparable across regimes)."""
        return self.per_example.mean()


def _draw(policy: FlowMatchingPolicy, n: int, generator: torch.Generator | None) -> tuple[torch.Tensor, torch.Tensor]:
    cfg = policy.cfg
    noise = flow.sample_noise((n, cfg.horizon, cfg.action_dim), generator)
    t = flow.sample_time(n, cfg.time_beta_alpha, cfg.time_s, generator)
    return noise, t


def _terms(policy, batch, noise, t, draws, aux_weight):
    target = batch.get("aux_target") if aux_weight > 0 else None
    per, aux = policy.loss_terms(batch, noise=noise, t=t, draws=draws, aux_target=target)
    return per, aux


def standard_loss(policy: FlowMatchingPolicy, batch: dict, generator: torch.Generator | None = None,
                  draws: int = 1, aux_weight: float = 0.0) -> LossOutput:
    """Independent noise and time per example (and per draw); loss = mean over the B
    examples (+ ``aux_weight`` x the auxiliary loss when the batch has ``aux_target``)."""
    b = batch["lang_emb"].shape[0]
    noise, t = _draw(policy, draws * b, generator)
    per, aux = _terms(policy, batch, noise, t, draws, aux_weight)
    loss = per.mean()
    if aux is not None:
        loss = loss + aux_weight * aux.mean()
    return LossOutput(loss, per, noise, t, None if aux is None else aux.mean())


def ect_pair_loss(policy: FlowMatchingPolicy, batch: dict, generator: torch.Generator | None = None,
                  draws: int = 1, aux_weight: float = 0.0, reduction: str = "sum") -> LossOutput:
    """Pairs (i, i + B/2) share a0 and t (in every draw); loss = mean_i [L_i + L_{i+B/2}]
    (``reduction="sum"``, the paper's) or half that (``"mean"``, the per-example-mean control)."""
    b = batch["lang_emb"].shape[0]
    if b % 2:
        raise ValueError(f"ect_pair_loss needs an even batch (pairs), got {b}")
    if reduction not in ("sum", "mean"):
        raise ValueError(f"reduction must be 'sum' or 'mean', got {reduction!r}")
    p = b // 2
    noise_p, t_p = _draw(policy, draws * p, generator)
    if draws == 1:
        noise = torch.cat([noise_p, noise_p], dim=0)
        t = torch.cat([t_p, t_p], dim=0)
    else:   # draw-major rows j * B + i: draw j of example i; both halves share draw j of pair i
        npj, tpj = noise_p.view(draws, p, *noise_p.shape[1:]), t_p.view(draws, p)
        noise = torch.cat([npj, npj], dim=1).reshape(draws * b, *noise_p.shape[1:])
        t = torch.cat([tpj, tpj], dim=1).reshape(draws * b)
    per, aux = _terms(policy, batch, noise, t, draws, aux_weight)
    loss = (per[:p] + per[p:]).mean()
    if reduction == "mean":
        loss = 0.5 * loss
    if aux is not None:
        loss = loss + aux_weight * aux.mean()
    return LossOutput(loss, per, noise, t, None if aux is None else aux.mean())
