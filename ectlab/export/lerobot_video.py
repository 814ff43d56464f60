"""The LeRobot export's videos: one H.264 mp4 per episode and camera, joined per file
by stream copy, and the frame times read back to check them.  The codec settings and
the ffmpeg calls are :mod:`ectlab.io.video`'s; this module adds LeRobot's GOP of 2 (a
keyframe every second frame, no B-frames), the concatenation and :class:`ExportError`."""
from __future__ import annotations

import os
import re
import subprocess
from pathlib import Path
from typing import Sequence

import numpy as np

from ..io.video import BITEXACT, DEFAULT_CRF, encode_h264, run_ffmpeg
from .lerobot_layout import ExportError


def _checked(r: subprocess.CompletedProcess, what: str) -> subprocess.CompletedProcess:
    """``r``, an ffmpeg run, if it succeeded; else :class:`ExportError` with ffmpeg's message."""
    if r.returncode != 0:
        raise ExportError(f"ffmpeg failed {what}: {r.stderr.decode(errors='replace').strip()}")
    return r


def encode_video(frames: np.ndarray, path: str | os.PathLike, fps: int, crf: int = DEFAULT_CRF) -> None:
    """Encode ``frames`` (T, H, W, 3) uint8 RGB (H, W even) as one H.264 yuv420p mp4 at
    ``fps`` frames per second (settings: :mod:`ectlab.export.lerobot`, :mod:`ectlab.io.video`),
    every second frame a keyframe, no B-frames."""
    frames = np.ascontiguousarray(frames)
    if frames.dtype != np.uint8 or frames.ndim != 4 or frames.shape[-1] != 3:
        raise ValueError(f"frames must be (T, H, W, 3) uint8, got {frames.shape} {frames.dtype}")
    T, H, W, _ = frames.shape
    if H % 2 or W % 2:
        raise ExportError(f"yuv420p needs an even image size, got {H}x{W} ({path})")
    _checked(encode_h264(frames, path, str(fps), crf, keyframe_args=("-g", "2", "-bf", "0")), f"encoding {path}")


def concat_videos(parts: Sequence[str | os.PathLike], path: str | os.PathLike) -> None:
    """Join mp4 files of identical encoding settings into ``path`` by stream copy."""
    path = Path(path)
    listing = path.with_name(path.name + ".txt")
    with open(listing, "w", encoding="utf-8") as fh:
        for p in parts:
            quoted = str(Path(p).resolve()).replace("'", "'\\''")
            fh.write(f"file '{quoted}'\n")
    try:
        _checked(run_ffmpeg(["-y", "-f", "concat", "-safe", "0", "-i", str(listing), "-map", "0:v:0", "-c", "copy",
                             *BITEXACT, str(path)]), f"joining videos into {path}")
    finally:
        listing.unlink()


def video_frame_timestamps(path: str | os.PathLike) -> np.ndarray:
    """Presentation time (s) of every frame of an mp4's first video stream, sorted (T,) float64."""
    r = _checked(run_ffmpeg(["-i", str(path), "-map", "0:v:0", "-c", "copy", "-f", "framemd5", "-"]),
                 f"reading the frame times of {path}")
    num = den = None
    pts = []
    for line in r.stdout.decode().splitlines():
        m = re.match(r"#tb 0:\s*(\d+)/(\d+)", line)
        if m:
            num, den = int(m.group(1)), int(m.group(2))
        elif line and not line.startswith("#"):
            pts.append(int(line.split(",")[2]))
    if num is None:
        raise ExportError(f"no video stream time base in {path}")
    return np.sort(np.asarray(pts, dtype=np.float64)) * num / den
