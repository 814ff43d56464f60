"""Rollout videos: agent-view frames -> an H.264 mp4 that browsers play.

The frames are upscaled with nearest neighbour by the smallest integer factor that makes
the shorter side at least ``min_size`` pixels (64 px renders -> 256 px), padded with black
to even sides (yuv420p needs them), and encoded by the ffmpeg binary that imageio-ffmpeg
ships (:func:`imageio_ffmpeg.get_ffmpeg_exe`): libx264, yuv420p, BT.709 colour tags,
``+faststart``. The encoder runs single-threaded with ffmpeg's bit-exact flags and no
metadata, so the same frames give a byte-identical file (same ffmpeg build; tested).
"""
from __future__ import annotations

import math
import os
import subprocess
import tempfile
from fractions import Fraction
from pathlib import Path
from typing import Sequence

import numpy as np

DEFAULT_MIN_SIZE = 256   # px, shorter side of the written video
DEFAULT_CRF = 18         # x264 constant rate factor (lower: better quality, larger file)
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
    import imageio_ffmpeg
    path = Path(path)
    if not (isinstance(fps, (int, float, Fraction)) and math.isfinite(float(fps)) and float(fps) > 0):
        raise ValueError(f"fps must be a positive number, got {fps!r}")
    arr = video_frames(frames, min_size)
    _check_target(path)
    t, h, w = arr.shape[:3]
    rate = Fraction(fps).limit_denominator(1001)
    tmp = path.with_name(path.name + ".partial")
    cmd = [imageio_ffmpeg.get_ffmpeg_exe(), "-hide_banner", "-nostdin", "-loglevel", "error", "-y",
           "-f", "rawvideo", "-pix_fmt", "rgb24", "-s", f"{w}x{h}", "-r", str(rate), "-i", "-",
           "-an", "-vf", f"scale=out_color_matrix=bt709:out_range=tv,{_COLOUR}",
           "-c:v", "libx264", "-preset", "medium", "-crf", str(int(crf)), "-pix_fmt", "yuv420p",
           "-threads", "1", "-map_metadata", "-1", "-fflags", "+bitexact", "-flags:v", "+bitexact",
           "-movflags", "+faststart", "-f", "mp4", str(tmp)]
    with tempfile.TemporaryFile() as err:
        try:
            proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, stderr=err)
        except OSError as e:
            raise VideoError(f"cannot write video {path}: ffmpeg did not start ({e})") from e
        try:
            for f in arr:
                proc.stdin.write(f.tobytes())
            proc.stdin.close()
        except BrokenPipeError:
            pass                       # ffmpeg stopped early; its exit status and stderr say why
        rc = proc.wait()
        err.seek(0)
        msg = err.read().decode(errors="replace").strip()
    if rc != 0 or not tmp.is_file():
        tmp.unlink(missing_ok=True)
        raise VideoError(f"cannot write video {path}: ffmpeg exited with status {rc}: {msg[-800:]}")
    os.replace(tmp, path)
    return path


def read_mp4(path: str | os.PathLike) -> np.ndarray:
    """Decode a video to (T, H, W, 3) uint8 frames; a missing or unreadable file raises
    :class:`VideoError` naming it."""
    import imageio.v3 as iio
    path = Path(path)
    if not path.is_file():
        raise VideoError(f"video not found: {path}")
    try:
        arr = iio.imread(path, plugin="FFMPEG")
    except Exception as e:
        raise VideoError(f"cannot read video {path}: {type(e).__name__}: {e}") from e
    arr = np.asarray(arr)
    if arr.ndim != 4 or arr.shape[0] == 0:
        raise VideoError(f"cannot read video {path}: no frames decoded")
    return arr
