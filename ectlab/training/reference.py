"""The training update as implemented at b70cc45, frozen: the bit-exactness reference.

:func:`train_step` (per-tensor ``clip_grad_norm_``, ``optimizer.step()`` and EMA update)
and :func:`get_batch` (per-example random-shift loop) are verbatim copies of the code the
fast path in :mod:`ectlab.training.train`, :mod:`~ectlab.training.flat_update`,
:mod:`~ectlab.training.dataset` and :mod:`~ectlab.training.augment` replaced.  They are
used by ``tests/test_training.py`` (the fast path must give bit-identical weights, EMA and
optimiser state) and by ``bench/train_speed.py`` (milliseconds per update of this
implementation against the current one, in the same run).  Do not optimise this module.
"""
from __future__ import annotations

import numpy as np
import torch

from ..policy.config import CAMERA_KEYS


# ----------------------------------------------------------------------------- augment (b70cc45)
def random_shift(images: torch.Tensor, pad: int = 4, generator: torch.Generator | None = None) -> torch.Tensor:
    if pad <= 0:
        return images
    b, h, w, _ = images.shape
    off = torch.randint(0, 2 * pad + 1, (b, 2), generator=generator).tolist()
    dev = images.device
    c = images.shape[-1]
    ri = torch.arange(-pad, h + pad, device=dev).clamp_(0, h - 1)
    rows = images.index_select(1, ri).view(b, h + 2 * pad, w * c)       # (B, H+2p, W*C), rows edge-replicated
    padded = torch.cat([rows[..., :c].repeat(1, 1, pad), rows, rows[..., -c:].repeat(1, 1, pad)], dim=2)
    padded = padded.view(b, h + 2 * pad, w + 2 * pad, c)                 # (B, H+2p, W+2p, C)
    out = torch.empty_like(images)
    for i, (dy, dx) in enumerate(off):
        out[i] = padded[i, dy:dy + h, dx:dx + w]
    return out


def color_jitter(images: torch.Tensor, strength: float, generator: torch.Generator | None = None) -> torch.Tensor:
    if strength <= 0:
        return images
    b = images.shape[0]
    u = (torch.rand((b, 5), generator=generator) * 2.0 - 1.0) * float(strength)
    x = images.float()
    mean = x.mean(dim=(1, 2, 3), keepdim=True)
    contrast = (1.0 + u[:, 0]).view(b, 1, 1, 1)
    gain = (1.0 + 0.5 * u[:, 1:4]).view(b, 1, 1, 3)
    bright = (64.0 * u[:, 4]).view(b, 1, 1, 1)
    x = ((x - mean) * contrast + mean) * gain + bright
    return x.round_().clamp_(0, 255).to(images.dtype)


def camera_dropout(images: torch.Tensor, p: float, generator: torch.Generator | None = None) -> torch.Tensor:
    if p <= 0:
        return images
    keep = torch.rand(images.shape[0], generator=generator) >= float(p)
    return images * keep.view(-1, 1, 1, 1).to(images.dtype)


# ----------------------------------------------------------------------------- DemoDataset.get_batch (b70cc45)
def get_batch(ds, indices: np.ndarray | torch.Tensor, generator: torch.Generator | None = None,
              shift_pad: int = 0, color_strength: float = 0.0,
              wrist_dropout: float = 0.0, agent_dropout: float = 0.0) -> dict[str, torch.Tensor]:
    """``ds.get_batch(...)`` of a :class:`~ectlab.training.dataset.DemoDataset` at b70cc45."""
    idx = torch.as_tensor(np.asarray(indices), dtype=torch.long)
    av = ds.agentview.index_select(0, idx)
    wr = ds.wrist.index_select(0, idx)
    if shift_pad > 0:
        av = random_shift(av, shift_pad, generator)
        wr = random_shift(wr, shift_pad, generator)
    if color_strength > 0:
        g_state = None if generator is None else generator.get_state()
        av = color_jitter(av, color_strength, generator)
        if generator is not None:            # same photometric draw for the wrist view
            generator.set_state(g_state)
        wr = color_jitter(wr, color_strength, generator)
    if wrist_dropout > 0:
        wr = camera_dropout(wr, wrist_dropout, generator)
    if agent_dropout > 0:
        av = camera_dropout(av, agent_dropout, generator)
    chunk = ds.chunk_index.index_select(0, idx)                               # (B, Hc)
    instr = ds.example_instruction.index_select(0, idx)
    return {
        CAMERA_KEYS[0]: av,
        CAMERA_KEYS[1]: wr,
        "proprio": ds.proprio.index_select(0, idx),
        "lang_emb": ds.lang_table.index_select(0, instr),
        "actions": ds.actions[chunk],                                         # (B, Hc, A)
        "action_mask": ds.chunk_mask.index_select(0, idx),
        "index": idx,
        "instruction_id": instr,
    }


# ----------------------------------------------------------------------------- EMA.update / train_step (b70cc45)
@torch.no_grad()
def ema_update(ema, model: torch.nn.Module, step: int) -> None:
    """``EMA.update`` at b70cc45 (on an :class:`~ectlab.training.train.EMA`'s shadow)."""
    d = min(ema.decay, (1.0 + step) / (10.0 + step))
    for k, v in model.state_dict().items():
        if k in ema.param_names:
            ema.shadow[k].mul_(d).add_(v.detach(), alpha=1.0 - d)
        else:
            ema.shadow[k].copy_(v)


def train_step(policy, optimizer: torch.optim.Optimizer, scheduler, ema, batch: dict, loss_fn,
               generator: torch.Generator, grad_clip: float, step: int) -> dict:
    """``ectlab.training.train_step`` at b70cc45."""
    lr = optimizer.param_groups[0]["lr"]
    res = loss_fn(policy, batch, generator)
    optimizer.zero_grad(set_to_none=True)
    res.loss.backward()
    params = [p for p in policy.parameters() if p.grad is not None]
    if grad_clip > 0:
        gn = torch.nn.utils.clip_grad_norm_(params, grad_clip)
    else:
        gn = torch.linalg.vector_norm(torch.stack([p.grad.detach().norm() for p in params]))
    optimizer.step()
    scheduler.step()
    if ema is not None:
        ema_update(ema, policy, step)
    return {"loss": res.loss.item(), "lr": float(lr), "example_loss": res.example_loss.item(), "grad_norm": float(gn),
            "aux_loss": "" if res.aux is None else res.aux.item()}
