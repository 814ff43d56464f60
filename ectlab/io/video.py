"""The ffmpeg video codec shared by the rollout videos (:mod:`ectlab.eval.video`) and the
LeRobot export (:mod:`ectlab.export.lerobot`).

Both write H.264 (libx264, preset medium, constant rate factor ``crf``), pixel format
yuv420p, from raw RGB frames piped to the ffmpeg binary that imageio-ffmpeg ships
(:func:`ffmpeg_exe`), with one encoder thread (x264's output depends on its thread count),
ffmpeg's bit-exact flags and no metadata (:data:`BITEXACT`): the same frames give a
byte-identical file for the same ffmpeg / x264 build.  Both read frames back as RGB
through imageio-ffmpeg (:func:`decode_rgb`).  The module imports the standard library and
numpy only (imageio-ffmpeg lazily).
"""
from __future__ import annotations

import os
import subprocess
from typing import Sequence

import numpy as np

DEFAULT_CRF = 18                  # x264's "visually lossless" rate factor
PIX_FMT = "yuv420p"
QUIET = ("-hide_banner", "-nostdin", "-loglevel", "error")
BITEXACT = ("-fflags", "+bitexact", "-flags:v", "+bitexact", "-map_metadata", "-1")


def ffmpeg_exe() -> str:
    """The ffmpeg binary of imageio-ffmpeg."""
    import imageio_ffmpeg
    return imageio_ffmpeg.get_ffmpeg_exe()


def run_ffmpeg(args: Sequence[str], stdin: bytes | None = None) -> subprocess.CompletedProcess:
    """Run ``ffmpeg`` (quiet: errors only) with ``args``; stdout and stderr are captured and
    the exit status is left to the caller.  ``OSError`` if ffmpeg does not start."""
    return subprocess.run([ffmpeg_exe(), *QUIET, *args], input=stdin, capture_output=True)


def encode_h264(frames: np.ndarray, path: str | os.PathLike, rate: str, crf: int = DEFAULT_CRF, *,
                video_filter: str | None = None, keyframe_args: Sequence[str] = (),
                muxer_args: Sequence[str] = ()) -> subprocess.CompletedProcess:
    """Encode ``frames`` ((T, H, W, 3) uint8 RGB, H and W even) at ``rate`` frames per
    second (a number or a fraction ``"num/den"``) into ``path`` with the shared settings;
    ``video_filter``: an ffmpeg ``-vf`` chain, ``keyframe_args`` (e.g. ``-g 2 -bf 0``) and
    ``muxer_args`` (e.g. ``-movflags +faststart -f mp4``) are added where ffmpeg reads them.
    Returns ffmpeg's completed process (the caller checks ``returncode``)."""
    frames = np.ascontiguousarray(frames)
    _, h, w, _ = frames.shape
    vf = ["-vf", video_filter] if video_filter else []
    return run_ffmpeg(["-y", "-f", "rawvideo", "-pix_fmt", "rgb24", "-s", f"{w}x{h}", "-framerate", str(rate),
                       "-i", "pipe:0", "-an", *vf, "-c:v", "libx264", "-preset", "medium", "-crf", str(int(crf)),
                       *keyframe_args, "-threads", "1", "-pix_fmt", PIX_FMT, *BITEXACT, *muxer_args, str(path)],
                      stdin=frames.tobytes())


def decode_rgb(path: str | os.PathLike) -> np.ndarray:
    """Every frame of a video decoded to RGB: (T, H, W, 3) uint8 (ffmpeg's yuv -> rgb24)."""
    import imageio_ffmpeg
    gen = imageio_ffmpeg.read_frames(str(path), pix_fmt="rgb24")
    meta = next(gen)
    w, h = meta["size"]
    frames = [np.frombuffer(b, np.uint8).reshape(h, w, 3) for b in gen]
    return np.stack(frames) if frames else np.zeros((0, h, w, 3), np.uint8)
