"""Image augmentation, drawn independently per example: random shift (DrQ-style),
colour jitter and camera dropout.

``random_shift`` pads each image by ``pad`` pixels with edge replication and crops a
random H x W window: output pixel (i, j) of example b is input pixel
(clamp(i + dy_b - pad), clamp(j + dx_b - pad)) with dy_b, dx_b uniform in {0, ..., 2 pad}.
"""
from __future__ import annotations

import torch


def random_shift(images: torch.Tensor, pad: int = 4, generator: torch.Generator | None = None) -> torch.Tensor:
    """images (B, H, W, C) (any dtype, typically uint8) -> shifted copy (B, H, W, C).

    Offsets (dy, dx) are drawn on CPU from ``generator``: 2 integers per example.
    Three gathers, no per-example loop: the source rows of every output row (vertical
    shift and edge replication), the columns padded by edge replication, then each output
    row as the contiguous run of W*C values that starts at column dx of its padded row.
    """
    if pad <= 0:
        return images
    b, h, w, c = images.shape
    off = torch.randint(0, 2 * pad + 1, (b, 2), generator=generator)
    if b == 0:
        return images.clone()
    dev = images.device
    off = off.to(dev)
    n, wp = b * h, w + 2 * pad
    src = (torch.arange(h, device=dev) - pad + off[:, :1]).clamp_(0, h - 1) + (torch.arange(b, device=dev) * h)[:, None]
    rows = images.reshape(n, w, c).index_select(0, src.view(-1))                     # (B*H, W, C)
    padded = torch.cat([rows[:, :1].expand(n, pad, c), rows, rows[:, -1:].expand(n, pad, c)], dim=1)  # (B*H, W+2p, C)
    start = (torch.arange(n, device=dev).view(b, h) * wp + off[:, 1:]).view(-1)       # in units of C values
    runs = padded.view(-1).unfold(0, w * c, c)                                        # run k starts at value k*C
    return runs.index_select(0, start).view(b, h, w, c)


def color_jitter(images: torch.Tensor, strength: float, generator: torch.Generator | None = None) -> torch.Tensor:
    """images (B, H, W, 3) uint8 -> jittered copy (B, H, W, 3) uint8.

    Per example: a brightness offset ``U(-s, s) * 64``, a contrast factor ``1 + U(-s, s)``
    about the image mean and a per-channel gain ``1 + U(-s, s) / 2`` (5 draws per example
    from ``generator``), then clamped to [0, 255].  ``strength <= 0`` returns the input."""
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
    """Blank whole images (B, H, W, C) with probability ``p`` each (one draw per example);
    a blanked image is all zeros.  ``p <= 0`` returns the input."""
    if p <= 0:
        return images
    keep = torch.rand(images.shape[0], generator=generator) >= float(p)
    return images * keep.view(-1, 1, 1, 1).to(images.dtype)
