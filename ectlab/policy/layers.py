"""Building blocks shared by the two policy families.

Shape letters: B batch, H action horizon, A action dim, P prefix / feature tokens,
D model width, h heads, d head dim (D = h * d), G vision grid, C channels.
"""
from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from .config import CAMERA_KEYS, PROPRIO_DIMS, PROPRIO_KEYS, PolicyConfig


def quat_to_rot6d(q: torch.Tensor) -> torch.Tensor:
    """Unit quaternions (..., 4) wxyz -> the first two columns of their rotation matrix,
    (..., 6) as (R00, R10, R20, R01, R11, R21).  q and -q give the same value."""
    q = q / q.norm(dim=-1, keepdim=True).clamp_min(1e-8)
    w, x, y, z = q.unbind(-1)
    c0 = torch.stack([1 - 2 * (y * y + z * z), 2 * (x * y + w * z), 2 * (x * z - w * y)], -1)
    c1 = torch.stack([2 * (x * y - w * z), 1 - 2 * (x * x + z * z), 2 * (y * z + w * x)], -1)
    return torch.cat([c0, c1], -1)


def proprio_features(raw: torch.Tensor, normalized: torch.Tensor, keys: tuple[str, ...]) -> torch.Tensor:
    """The proprio token's input: raw (B, 14) and z-scored (B, 14) proprio -> (B, F).

    Raw groups (``PROPRIO_KEYS``) are taken z-scored; ``ee_rot6d`` is computed from the raw
    quaternion.  An empty ``keys`` gives (B, 1) zeros (the token is then a learned constant)."""
    if not keys:
        return raw.new_zeros(raw.shape[0], 1)
    offs, o = {}, 0
    for k, d in zip(PROPRIO_KEYS, PROPRIO_DIMS):
        offs[k] = (o, o + d)
        o += d
    parts = []
    for k in keys:
        if k == "ee_rot6d":
            a, b = offs["ee_quat"]
            parts.append(quat_to_rot6d(raw[:, a:b]))
        else:
            a, b = offs[k]
            parts.append(normalized[:, a:b])
    return torch.cat(parts, -1)


def sinusoidal_embedding(t: torch.Tensor, dim: int, min_period: float = 4e-3, max_period: float = 4.0) -> torch.Tensor:
    """pi0-style sine-cosine embedding of scalar times. t: (B,) -> (B, dim)."""
    half = dim // 2
    frac = torch.linspace(0.0, 1.0, half, device=t.device, dtype=torch.float32)
    period = min_period * (max_period / min_period) ** frac
    arg = t.float()[:, None] * (2 * math.pi / period)[None, :]
    return torch.cat([torch.sin(arg), torch.cos(arg)], dim=-1)


class MLP(nn.Module):
    """(..., D) -> (..., D) with a GELU hidden layer of width ``hidden``."""

    def __init__(self, d: int, hidden: int) -> None:
        super().__init__()
        self.fc1 = nn.Linear(d, hidden)
        self.fc2 = nn.Linear(hidden, d)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.fc2(F.gelu(self.fc1(x)))


def split_heads(x: torch.Tensor, n_heads: int) -> torch.Tensor:
    """(B, N, D) -> (B, h, N, d)."""
    b, n, dm = x.shape
    return x.view(b, n, n_heads, dm // n_heads).transpose(1, 2)


def merge_heads(x: torch.Tensor) -> torch.Tensor:
    """(B, h, N, d) -> (B, N, D)."""
    b, h, n, d = x.shape
    return x.transpose(1, 2).reshape(b, n, h * d)


class VisionEncoder(nn.Module):
    """Small conv net trained from scratch, shared by both cameras.

    uint8 images (B, H, W, 3) -> tokens (B, G*G, D).  Pixels are scaled to [-1, 1].
    Stage 0 is a patchify conv (kernel = stride = ``vision_stem``: (B, C0, H/s, W/s)),
    every further stage a 3x3 stride-2 conv; each is followed by GroupNorm + GELU.  An
    adaptive average pool gives a G x G grid whose cells are projected to D.  Default
    64 px: (B, 32, 16, 16) -> (B, 64, 8, 8) -> pool (B, 64, 4, 4) -> (B, 16, 128).
    """

    def __init__(self, cfg: PolicyConfig) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        self.coords = bool(cfg.vision_coords)
        c_in = 5 if self.coords else 3
        for i, c in enumerate(cfg.vision_channels):
            conv = (nn.Conv2d(c_in, c, cfg.vision_stem, stride=cfg.vision_stem) if i == 0
                    else nn.Conv2d(c_in, c, 3, stride=2, padding=1))
            layers += [conv, nn.GroupNorm(cfg.vision_groups, c), nn.GELU()]
            c_in = c
        self.convs = nn.Sequential(*layers)
        self.grid = cfg.grid
        self.proj = nn.Linear(c_in, cfg.d_model)
        self.keypoints = bool(cfg.vision_keypoints)
        if self.keypoints:                      # spatial softmax: (x, y) per channel -> one token
            self.kp_proj = nn.Linear(2 * c_in, cfg.d_model)

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        x = images.permute(0, 3, 1, 2).float().mul_(1.0 / 127.5).sub_(1.0)      # (B, 3, H, W)
        if self.coords:                                                           # (B, 5, H, W)
            b, _, h, w = x.shape
            ys = torch.linspace(-1.0, 1.0, h, device=x.device).view(1, 1, h, 1).expand(b, 1, h, w)
            xs = torch.linspace(-1.0, 1.0, w, device=x.device).view(1, 1, 1, w).expand(b, 1, h, w)
            x = torch.cat([x, xs, ys], 1)
        x = self.convs(x)                                                         # (B, C, H', W')
        kp = spatial_softmax(x) if self.keypoints else None                      # (B, C, 2)
        if x.shape[-1] != self.grid or x.shape[-2] != self.grid:
            x = F.adaptive_avg_pool2d(x, self.grid)                               # (B, C, G, G)
        tok = self.proj(x.flatten(2).transpose(1, 2))                            # (B, G*G, D)
        if kp is not None:
            tok = torch.cat([tok, self.kp_proj(kp.flatten(1))[:, None]], 1)      # (B, G*G + 1, D)
        return tok


def spatial_softmax(x: torch.Tensor) -> torch.Tensor:
    """Feature maps (B, C, H, W) -> expected pixel coordinates (B, C, 2) in [-1, 1] (x, y)
    of each channel's softmax over its H x W positions (Levine et al. 2016; robomimic)."""
    b, c, h, w = x.shape
    p = torch.softmax(x.flatten(2), dim=-1).view(b, c, h, w)
    xs = torch.linspace(-1.0, 1.0, w, device=x.device, dtype=x.dtype)
    ys = torch.linspace(-1.0, 1.0, h, device=x.device, dtype=x.dtype)
    return torch.stack([(p.sum(2) * xs).sum(-1), (p.sum(3) * ys).sum(-1)], dim=-1)


class ObservationTokenizer(nn.Module):
    """Observation -> token sequence (B, P, D), P = 2*G*G + 2, shared by both families.

    Order: agent-view grid (G*G), wrist grid (G*G), language token, proprio token.
    Inputs: images (B, H, W, 3) uint8 per camera, ``lang`` (B, 384) frozen sentence
    embedding (linear projection -> 1 token), ``proprio`` (B, F) the features of
    :func:`proprio_features` (linear projection -> 1 token).  A learned embedding per token position (which also
    tells the cameras apart) is added.
    """

    def __init__(self, cfg: PolicyConfig) -> None:
        super().__init__()
        self.vision = VisionEncoder(cfg)
        self.lang_proj = nn.Linear(cfg.lang_dim, cfg.d_model)
        self.proprio_proj = nn.Linear(max(1, cfg.proprio_feature_dim), cfg.d_model)
        self.pos = nn.Parameter(torch.randn(cfg.num_prefix_tokens, cfg.d_model) * 0.02)
        self.n_img = cfg.tokens_per_camera

    def forward(self, images: list[torch.Tensor], lang: torch.Tensor, proprio: torch.Tensor) -> torch.Tensor:
        b = lang.shape[0]
        vis = self.vision(torch.cat(images, dim=0))                               # (n_cam*B, G*G, D)
        vis = vis.view(len(images), b, self.n_img, -1).transpose(0, 1).reshape(b, len(images) * self.n_img, -1)
        tok = torch.cat([vis, self.lang_proj(lang)[:, None], self.proprio_proj(proprio)[:, None]], dim=1)
        return tok + self.pos                                                     # (B, P, D)


class TransformerBlock(nn.Module):
    """Pre-LN bidirectional self-attention block, (B, N, D) -> (B, N, D).

    ``kv_only=True`` builds only the LayerNorm and K/V projections: used for the last
    prefix layer of the ``prefix`` family, whose output is never read (only its K/V
    are), exactly as in pi0 where the action expert reads the final layer's cache.
    ``forward`` returns (x_out or None, K (B, h, N, d), V (B, h, N, d)).
    """

    def __init__(self, d: int, n_heads: int, mlp_hidden: int, kv_only: bool = False) -> None:
        super().__init__()
        self.n_heads = n_heads
        self.kv_only = kv_only
        self.norm1 = nn.LayerNorm(d)
        if kv_only:
            self.kv = nn.Linear(d, 2 * d)
        else:
            self.qkv = nn.Linear(d, 3 * d)
            self.out = nn.Linear(d, d)
            self.norm2 = nn.LayerNorm(d)
            self.mlp = MLP(d, mlp_hidden)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor | None, torch.Tensor, torch.Tensor]:
        h = self.norm1(x)
        if self.kv_only:
            k, v = self.kv(h).chunk(2, dim=-1)
            return None, split_heads(k, self.n_heads), split_heads(v, self.n_heads)
        q, k, v = (split_heads(z, self.n_heads) for z in self.qkv(h).chunk(3, dim=-1))
        x = x + self.out(merge_heads(F.scaled_dot_product_attention(q, k, v)))
        x = x + self.mlp(self.norm2(x))
        return x, k, v


def camera_images(batch: dict) -> list[torch.Tensor]:
    """The two camera tensors of a batch, each (B, H, W, 3) uint8, in CAMERA_KEYS order."""
    return [batch[k] for k in CAMERA_KEYS]
