"""Rollout videos: agent-view frames -> an H.264 mp4 that browsers play.

The frames are upscaled with nearest neighbour by the smallest integer factor that makes
the shorter side at least ``min_size`` pixels (64 px renders -> 256 px), padded with black
to even sides (yuv420p needs them), and encoded with the shared codec settings of
:mod:`ectlab.io.video` (libx264, yuv420p, one thread, bit-exact, no metadata: the same frames
give a byte-identical file for the same ffmpeg build; tested), plus BT.709 colour tags and
``+faststart``.
"""
from __future__ import annotations

import math
import os
from fractions import Fraction
from pathlib import Path
from typing import Sequence

import numpy as np

from ..io.atomic import atomic_path
from ..io.video import DEFAULT_CRF, decode_rgb, encode_h264

DEFAULT_MIN_SIZE = 256   # px, shorter side of the written video
_COLOUR = "setparams=range=tv:color_primaries=bt709:color_trc=bt709:colorspace=bt709"


class VideoError(RuntimeError):
    """A video cannot be written or read (the message names the path)."""


def upscale_factor(height: int, width: int, min_size: int = DEFAULT_MIN_SIZE) -> int:
    """Smallest integer k >= 1 with ``k * min(height, width) >= min_size``."""
    if height < 1 or width < 1:
        raise ValueError(f"frame size must be positive, got {height}x{width}")
    return max(1, math.ceil(int(min_size) / min(int(height), int(width))))


def video_frames(frames: Sequence[np.ndarray] | np.ndarray, min_size: int = DEFAULT_MIN_SIZE) -> np.ndarray:
    """The frames as written: ``frames`` (T, H, W, 3) uint8 -> (T, H', W', 3) uint8, H' and W'
    even, the image upscaled by :func:`upscale_factor` (nearest neighbour) at the top left,
    black padding (at most one row / column) at the bottom / right."""
    arr = _check_frames(frames)
    k = upscale_factor(arr.shape[1], arr.shape[2], min_size)
    if k > 1:
        arr = arr.repeat(k, axis=1).repeat(k, axis=2)
    ph, pw = arr.shape[1] % 2, arr.shape[2] % 2
    if ph or pw:
        arr = np.pad(arr, ((0, 0), (0, ph), (0, pw), (0, 0)))
    return arr


def _check_frames(frames) -> np.ndarray:
    if frames is None or len(frames) == 0:
        raise ValueError("a video needs at least one frame, got none")
    shapes = {np.shape(f) for f in frames}
    if len(shapes) != 1:
        raise ValueError(f"all frames must have one shape, got {sorted(shapes)}")
    arr = np.asarray(frames)
    if arr.ndim != 4 or arr.shape[3] != 3:
        raise ValueError(f"frames must be (T, H, W, 3) RGB, got shape {arr.shape}")
    if arr.dtype != np.uint8:
        raise ValueError(f"frames must be uint8, got {arr.dtype}")
    return np.ascontiguousarray(arr)


def _check_target(path: Path) -> None:
    parent = path.parent
    if not parent.exists():
        raise VideoError(f"cannot write video {path}: folder {parent} does not exist")
    if not parent.is_dir():
        raise VideoError(f"cannot write video {path}: {parent} is not a folder")
    if path.is_dir():
        raise VideoError(f"cannot write video {path}: it is a folder")
    if not os.access(parent, os.W_OK):
        raise VideoError(f"cannot write video {path}: folder {parent} is not writable")


def write_mp4(path: str | os.PathLike, frames: Sequence[np.ndarray] | np.ndarray, fps: float,
              min_size: int = DEFAULT_MIN_SIZE, crf: int = DEFAULT_CRF) -> Path:
    """Write ``frames`` ((T, H, W, 3) uint8, one per control step) as an mp4 at ``fps`` frames
    per second (the control rate). The folder must exist; the file is written to a
    temporary name beside it and renamed when complete. Returns the path."""
    path = Path(path)
    if not (isinstance(fps, (int, float, Fraction)) and math.isfinite(float(fps)) and float(fps) > 0):
        raise ValueError(f"fps must be a positive number, got {fps!r}")
    arr = video_frames(frames, min_size)
    _check_target(path)
    rate = Fraction(fps).limit_denominator(1001)
    with atomic_path(path) as tmp:
        try:
            r = encode_h264(arr, tmp, str(rate), crf, video_filter=f"scale=out_color_matrix=bt709:out_range=tv,{_COLOUR}",
                            muxer_args=("-movflags", "+faststart", "-f", "mp4"))
        except OSError as e:
            raise VideoError(f"cannot write video {path}: ffmpeg did not start ({e})") from e
        if r.returncode != 0 or not tmp.is_file():
            tmp.unlink(missing_ok=True)
            msg = r.stderr.decode(errors="replace").strip()
            raise VideoError(f"cannot write video {path}: ffmpeg exited with status {r.returncode}: {msg[-800:]}")
    return path


def read_mp4(path: str | os.PathLike) -> np.ndarray:
    """Decode a video to (T, H, W, 3) uint8 frames; a missing or unreadable file raises
    :class:`VideoError` naming it."""
    path = Path(path)
    if not path.is_file():
        raise VideoError(f"video not found: {path}")
    try:
        arr = decode_rgb(path)
    except Exception as e:
        raise VideoError(f"cannot read video {path}: {type(e).__name__}: {e}") from e
    arr = np.asarray(arr)
    if arr.ndim != 4 or arr.shape[0] == 0:
        raise VideoError(f"cannot read video {path}: no frames decoded")
    return arr
