"""Export ectlab demonstrations and counterparts as a LeRobot dataset (format v3.0).

    python -m ectlab.export.lerobot --demos results/demos/*/*.hdf5 \\
        --counterparts results/counterparts/*/*.hdf5 \\
        --pair-index results/counterparts/pair_index.csv --out results/export/lerobot

writes, under ``--out`` (LeRobot ``codebase_version`` "v3.0"; LeRobot itself is not a
dependency: the files are written with pyarrow and the ffmpeg of imageio-ffmpeg)::

    meta/info.json                              format version, fps, features, path templates, totals
    meta/stats.json                             min/max/mean/std/count/q01..q99 of every feature
    meta/tasks.parquet                          one row per instruction (index: the text; task_index)
    meta/episodes/chunk-000/file-000.parquet    one row per episode (columns below)
    data/chunk-000/file-000.parquet             one row per frame, one row group per episode
    videos/observation.images.agentview/chunk-000/file-000.mp4   episodes concatenated
    videos/observation.images.wrist/chunk-000/file-000.mp4
    README.md                                   dataset card (repo id, how to load it)

Files roll over to ``file-001``, ... (and to ``chunk-001`` after ``chunks_size`` files) by
LeRobot's size rule: an episode starts a new file when adding it would reach the limit
(data: the episode's uncompressed Arrow size against ``data_files_size_in_mb``; videos:
the episode's encoded mp4 against ``video_files_size_in_mb``; each camera on its own).

Frames.  ``observation.state`` (14,) float32 is ``obs/ee_pos`` (3, m), ``obs/ee_quat``
(4, w x y z), ``obs/gripper_qpos`` (1, finger opening in m) and ``obs/joint_pos`` (6,
rad), as stored; ``action`` (7,) float32 is the file's ``actions`` (delta EEF position,
delta rotation axis-angle, gripper; for counterparts the achieved translation, see
:mod:`ectlab.data.counterparts`); ``timestamp`` = frame_index / fps (float32); ``frame_index``,
``episode_index``, ``index`` (the global frame) and ``task_index`` are int64.

Videos.  ``obs/agentview_rgb`` becomes ``observation.images.agentview`` and
``obs/eye_in_hand_rgb`` ``observation.images.wrist``: H.264 (libx264 at constant rate
factor ``crf``, default 18), pixel format yuv420p (4:2:0 chroma, which every LeRobot
decoder reads; on small renders it costs a few grey levels at colour edges), a keyframe
every second frame and no B-frames (LeRobot's GOP of 2: cheap random access), one encoder
thread (x264's output depends on its thread count).  Every episode is encoded on its own
and the episodes of one file are joined by stream copy, so episode e spans
[from_timestamp, to_timestamp) = [n / fps, (n + length) / fps) of its file (n: frames of
the earlier episodes in that file) and frame k of the file sits at exactly k / fps
(checked after writing).

Episodes.  The originals first, then the counterparts, each sorted by file key
(``<directory>/<file name>``, e.g. ``spatial/spatial_00.hdf5``) and demo number.  Besides
LeRobot's columns (``episode_index``, ``tasks``, ``length``, ``data/chunk_index``,
``data/file_index``, ``dataset_from_index``, ``dataset_to_index``,
``videos/<key>/{chunk_index,file_index,from_timestamp,to_timestamp}``,
``stats/<feature>/<stat>``, ``meta/episodes/{chunk_index,file_index}``) each row has

===============================  ============================================================
``ectlab_source``                "demo" (an original) or "counterpart"
``ectlab_suite``, ``ectlab_task``  the task
``ectlab_file``, ``ectlab_demo``   the episode's own file key and demo group
``ectlab_source_file``           a counterpart's original: its file key (null for originals)
``ectlab_source_demo``           ... and its demo group (null for originals)
``ectlab_counterpart_of``        a counterpart's original as an episode_index (-1 for originals)
``ectlab_transform``             a counterpart's transform, from the pair index (null for originals)
``ectlab_counterpart_episodes``  an original's counterparts as episode indices ([] for counterparts)
===============================  ============================================================

Statistics are exact over all frames (LeRobot samples frames and estimates quantiles
from histograms): vectors per dimension, images per channel over every pixel, scaled to
[0, 1], shape (3, 1, 1); quantiles are numpy's linear ones.

Determinism.  Inputs are sorted, no file records a time or an absolute path, and the
parquet and JSON files are byte-identical on re-export.  The mp4 files are byte-identical
for the same ffmpeg / x264 build (the one imageio-ffmpeg ships), not across builds.
"""
from __future__ import annotations

import argparse
import itertools
import json
import math
import os
import re
import shutil
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import h5py
import numpy as np

from ..data.demos import IMAGE_KEYS, OBS_KEYS
from ..io import DemoFileError, demo_names, open_demo_file, resolve_pair_path
from ..io import as_str as _str
from ..io.video import BITEXACT, DEFAULT_CRF, PIX_FMT, decode_rgb, encode_h264, run_ffmpeg
from ..sim.robot import JOINT_NAMES

CODEBASE_VERSION = "v3.0"
CHUNKS_SIZE = 1000                # LeRobot's defaults
DATA_FILES_SIZE_IN_MB = 100
VIDEO_FILES_SIZE_IN_MB = 200
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
VIDEO_PATH = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
EPISODES_PATH = "meta/episodes/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
TASKS_PATH = "meta/tasks.parquet"
INFO_PATH = "meta/info.json"
STATS_PATH = "meta/stats.json"
ROBOT_TYPE = "ectlab_ur5e_like"   # the 6-DoF UR5e-like arm with a parallel-jaw gripper (ectlab.sim.robot)
DEFAULT_REPO_ID = "ectlab/default"
VIDEO_CODEC = "h264"

# LeRobot feature key -> ectlab obs key
CAMERAS = {"observation.images.agentview": "agentview_rgb", "observation.images.wrist": "eye_in_hand_rgb"}
STATE_KEYS = tuple(k for k in OBS_KEYS if k not in IMAGE_KEYS)   # ee_pos, ee_quat, gripper_qpos, joint_pos
STATE_NAMES = {
    "ee_pos": ["ee_pos.x", "ee_pos.y", "ee_pos.z"],
    "ee_quat": ["ee_quat.w", "ee_quat.x", "ee_quat.y", "ee_quat.z"],    # MuJoCo order
    "gripper_qpos": ["gripper_qpos.opening"],
    "joint_pos": [f"joint_pos.{n}" for n in JOINT_NAMES],
}
ACTION_NAMES = ["delta_ee_pos.x", "delta_ee_pos.y", "delta_ee_pos.z",
                "delta_ee_rot.x", "delta_ee_rot.y", "delta_ee_rot.z", "gripper"]
STATE_DIM = sum(len(STATE_NAMES[k]) for k in STATE_KEYS)
ACTION_DIM = len(ACTION_NAMES)
FRAME_INT_FEATURES = ("frame_index", "episode_index", "index", "task_index")
QUANTILES = (0.01, 0.10, 0.50, 0.90, 0.99)
QUANTILE_KEYS = tuple(f"q{round(q * 100):02d}" for q in QUANTILES)
STAT_KEYS = ("min", "max", "mean", "std", "count") + QUANTILE_KEYS

assert set(CAMERAS.values()) == set(IMAGE_KEYS) and set(STATE_KEYS) == set(STATE_NAMES)


class ExportError(RuntimeError):
    """Bad export input (pair index, links, shapes, options); the message names the file."""


# ----------------------------------------------------------------------------- statistics
def vector_stats(x: np.ndarray) -> dict[str, np.ndarray]:
    """Statistics of ``x`` (N, D) or (N,) over its N frames: ``min, max, mean, std``
    (population) and the quantiles ``q01 .. q99``, each (D,) float64 (D = 1 for (N,)),
    and ``count`` (1,) int64 = N."""
    a = np.asarray(x, dtype=np.float64)
    a = a.reshape(len(a), -1)
    if len(a) == 0:
        raise ValueError("statistics of an empty array")
    out = {"min": a.min(0), "max": a.max(0), "mean": a.mean(0), "std": a.std(0),
           "count": np.array([len(a)], dtype=np.int64)}
    for key, v in zip(QUANTILE_KEYS, np.quantile(a, QUANTILES, axis=0)):
        out[key] = v
    return out


def channel_histograms(frames: np.ndarray) -> np.ndarray:
    """Per-channel pixel counts of ``frames`` (T, H, W, 3) uint8: (3, 256) int64."""
    return np.stack([np.bincount(frames[..., c].reshape(-1), minlength=256) for c in range(frames.shape[-1])]
                    ).astype(np.int64)


def histogram_quantile(counts: np.ndarray, q: float) -> float:
    """The ``q`` quantile of the values 0..255 with multiplicities ``counts`` (256,), as
    ``np.quantile(values, q)`` (linear interpolation) on the expanded values would give."""
    counts = np.asarray(counts, dtype=np.int64)
    cum = np.cumsum(counts)
    n = int(cum[-1])
    h = (n - 1) * float(q)
    lo = math.floor(h)
    hi = min(lo + 1, n - 1)
    v_lo = int(np.searchsorted(cum, lo, side="right"))
    v_hi = int(np.searchsorted(cum, hi, side="right"))
    return v_lo + (h - lo) * (v_hi - v_lo)


def image_stats(hist: np.ndarray, n_frames: int) -> dict[str, np.ndarray]:
    """LeRobot image statistics from per-channel histograms ``hist`` (3, 256) of
    ``n_frames`` frames: each statistic (3, 1, 1) float64 in [0, 1] (pixel / 255) over
    every pixel of the frames, ``count`` (1,) int64 = ``n_frames``."""
    hist = np.asarray(hist, dtype=np.int64)
    v = np.arange(hist.shape[1], dtype=np.float64)
    n = hist.sum(1).astype(np.float64)
    mean = (hist * v).sum(1) / n
    var = (hist * (v[None] - mean[:, None]) ** 2).sum(1) / n
    present = hist > 0
    out = {"min": np.array([v[r].min() for r in present]), "max": np.array([v[r].max() for r in present]),
           "mean": mean, "std": np.sqrt(var)}
    for key, q in zip(QUANTILE_KEYS, QUANTILES):
        out[key] = np.array([histogram_quantile(h, q) for h in hist])
    out = {k: (x / 255.0).reshape(-1, 1, 1) for k, x in out.items()}
    out["count"] = np.array([int(n_frames)], dtype=np.int64)
    return {k: out[k] for k in STAT_KEYS}


# ----------------------------------------------------------------------------- video
def _run_ffmpeg(args: list[str], what: str, stdin: bytes | None = None) -> subprocess.CompletedProcess:
    r = run_ffmpeg(args, stdin=stdin)
    if r.returncode != 0:
        raise ExportError(f"ffmpeg failed {what}: {r.stderr.decode(errors='replace').strip()}")
    return r


def encode_video(frames: np.ndarray, path: str | os.PathLike, fps: int, crf: int = DEFAULT_CRF) -> None:
    """Encode ``frames`` (T, H, W, 3) uint8 RGB (H, W even) as one H.264 yuv420p mp4 at
    ``fps`` frames per second (settings: module docstring, :mod:`ectlab.io.video`), every
    second frame a keyframe, no B-frames."""
    frames = np.ascontiguousarray(frames)
    if frames.dtype != np.uint8 or frames.ndim != 4 or frames.shape[-1] != 3:
        raise ValueError(f"frames must be (T, H, W, 3) uint8, got {frames.shape} {frames.dtype}")
    T, H, W, _ = frames.shape
    if H % 2 or W % 2:
        raise ExportError(f"yuv420p needs an even image size, got {H}x{W} ({path})")
    r = encode_h264(frames, path, str(fps), crf, keyframe_args=("-g", "2", "-bf", "0"))
    if r.returncode != 0:
        raise ExportError(f"ffmpeg failed encoding {path}: {r.stderr.decode(errors='replace').strip()}")


def concat_videos(parts: Sequence[str | os.PathLike], path: str | os.PathLike) -> None:
    """Join mp4 files of identical encoding settings into ``path`` by stream copy."""
    path = Path(path)
    listing = path.with_name(path.name + ".txt")
    with open(listing, "w", encoding="utf-8") as fh:
        for p in parts:
            quoted = str(Path(p).resolve()).replace("'", "'\\''")
            fh.write(f"file '{quoted}'\n")
    try:
        _run_ffmpeg(["-y", "-f", "concat", "-safe", "0", "-i", str(listing), "-map", "0:v:0", "-c", "copy",
                     *BITEXACT, str(path)], f"joining videos into {path}")
    finally:
        listing.unlink()


def video_frame_timestamps(path: str | os.PathLike) -> np.ndarray:
    """Presentation time (s) of every frame of an mp4's first video stream, sorted (T,) float64."""
    r = _run_ffmpeg(["-i", str(path), "-map", "0:v:0", "-c", "copy", "-f", "framemd5", "-"],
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


def read_video_frames(path: str | os.PathLike) -> np.ndarray:
    """Decode every frame of an mp4 to RGB: (T, H, W, 3) uint8 (ffmpeg's yuv -> rgb24)."""
    return decode_rgb(path)


# ----------------------------------------------------------------------------- inputs
@dataclass
class _Episode:
    """One exported episode: a demo group of an original or counterpart file."""

    kind: str                   # "demo" or "counterpart"
    path: str                   # the file as given
    real: str                   # its canonical path (links are matched on it)
    file_key: str               # "<directory>/<file name>", the path recorded in the export
    demo: str
    suite: str
    task: str
    instruction: str
    length: int
    image_shapes: dict          # LeRobot camera key -> (H, W, 3)
    link_attrs: dict            # a counterpart's own source_file / source_demo / transform attrs
    index: int = -1
    source: "_Episode | None" = None
    transform: str | None = None
    counterparts: list = field(default_factory=list)


def file_key(path: str | os.PathLike) -> str:
    """The path recorded for an input file: its directory's name and its own name."""
    p = Path(os.path.abspath(path))
    return f"{p.parent.name}/{p.name}"


def _control_hz(f: h5py.File, path) -> float | None:
    if "env_args" not in f.attrs:
        return None
    try:
        hz = json.loads(_str(f.attrs["env_args"])).get("control_hz")
    except (json.JSONDecodeError, AttributeError) as e:
        raise DemoFileError(f"demo file has unreadable env_args: {path} ({e})") from e
    return None if hz is None else float(hz)


def _scan_group(f: h5py.File, path: str, name: str, kind: str) -> _Episode:
    g = f["data"][name]
    where = f"{path}: data/{name}"
    try:
        acts = g["actions"]
        T = int(acts.shape[0])
        if acts.shape != (T, ACTION_DIM) or T < 1:
            raise DemoFileError(f"{where}/actions has shape {acts.shape}, expected (T >= 1, {ACTION_DIM})")
        for k in STATE_KEYS:
            d = len(STATE_NAMES[k])
            if g["obs"][k].shape != (T, d):
                raise DemoFileError(f"{where}/obs/{k} has shape {g['obs'][k].shape}, expected ({T}, {d})")
        shapes = {}
        for key, obs_key in CAMERAS.items():
            ds = g["obs"][obs_key]
            if ds.ndim != 4 or ds.shape[0] != T or ds.shape[-1] != 3 or ds.dtype != np.uint8:
                raise DemoFileError(f"{where}/obs/{obs_key} is {ds.shape} {ds.dtype}, expected ({T}, H, W, 3) uint8")
            shapes[key] = tuple(int(s) for s in ds.shape[1:])
    except KeyError as e:
        raise DemoFileError(f"{where} lacks a dataset ({e})") from e
    instruction = g.attrs.get("instruction", f.attrs.get("instruction"))
    if instruction is None:
        raise DemoFileError(f"{where} has no instruction attribute (neither on the demo nor on the file)")
    links = {k: _str(g.attrs[k]) for k in ("source_file", "source_demo", "transform") if k in g.attrs}
    return _Episode(kind=kind, path=str(path), real=os.path.realpath(path), file_key=file_key(path), demo=name,
                    suite=_str(g.attrs.get("suite", f.attrs["suite"])),
                    task=_str(g.attrs.get("task", f.attrs.get("task", ""))),
                    instruction=_str(instruction), length=T, image_shapes=shapes, link_attrs=links)


def _scan_files(paths: Sequence[str], kind: str) -> tuple[list[_Episode], dict[str, float]]:
    """Episodes of ``paths`` in export order, and each file's declared control rate."""
    by_key: dict[str, str] = {}
    for p in paths:
        k = file_key(p)
        if k in by_key:
            raise ExportError(f"two {kind} files share the key {k!r}: {by_key[k]} and {p}")
        by_key[k] = str(p)
    episodes, rates = [], {}
    for k in sorted(by_key):
        p = by_key[k]
        with open_demo_file(p) as f:
            hz = _control_hz(f, p)
            if hz is not None:
                rates[p] = hz
            try:
                names = demo_names(f)
            except ValueError as e:
                raise DemoFileError(f"demo file has a group not named demo_<i>: {p} ({e})") from e
            try:
                episodes.extend(_scan_group(f, p, n, kind) for n in names)
            except OSError as e:
                raise DemoFileError(f"demo file is corrupt: {p} ({e})") from e
    return episodes, rates


def read_pair_links(pair_index: str | os.PathLike) -> dict[tuple[str, str], tuple[str, str, str]]:
    """(canonical counterpart file, counterpart demo) -> (canonical source file, source demo,
    transform) for every row of a pair-index CSV (``ectlab.data.counterparts.PAIR_COLUMNS``)."""
    import pandas as pd
    p = Path(pair_index)
    if not p.is_file():
        raise ExportError(f"pair index not found: {p}")
    try:
        df = pd.read_csv(p, dtype=str, keep_default_na=False)
    except (OSError, UnicodeDecodeError, pd.errors.ParserError, pd.errors.EmptyDataError) as e:
        raise ExportError(f"pair index unreadable: {p} ({e})") from e
    need = ["source_file", "source_demo", "counterpart_file", "counterpart_demo", "transform"]
    missing = [c for c in need if c not in df.columns]
    if missing:
        raise ExportError(f"pair index lacks the columns {missing}: {p}")
    links: dict = {}
    for sf, sd, cf, cd, tr in zip(*(df[c] for c in need)):
        key = (os.path.realpath(resolve_pair_path(cf, p.parent)), cd)
        val = (os.path.realpath(resolve_pair_path(sf, p.parent)), sd, tr)
        if links.get(key, val) != val:
            raise ExportError(f"pair index lists counterpart {cf}:{cd} twice with different sources: {p}")
        links[key] = val
    return links


def _link(demos: list[_Episode], cps: list[_Episode], pair_index: str) -> None:
    links = read_pair_links(pair_index)
    originals = {(e.real, e.demo): e for e in demos}
    for cp in cps:
        row = links.get((cp.real, cp.demo))
        if row is None:
            raise ExportError(f"counterpart {cp.path}: {cp.demo} has no row in the pair index {pair_index}")
        src_real, src_demo, transform = row
        src = originals.get((src_real, src_demo))
        if src is None:
            raise ExportError(f"counterpart {cp.path}: {cp.demo} is paired with {src_real}: {src_demo} "
                              f"(pair index {pair_index}), which is not among the exported demos")
        own = cp.link_attrs
        if (own.get("source_demo", src_demo) != src_demo or own.get("transform", transform) != transform
                or own.get("source_file", os.path.basename(src.path)) != os.path.basename(src.path)):
            raise ExportError(f"counterpart {cp.path}: {cp.demo} carries source/transform attributes {own} that "
                              f"disagree with the pair index {pair_index} ({src.path}: {src_demo}, {transform})")
        cp.source, cp.transform = src, transform


def _fps(rates: dict[str, float], fps: float | None) -> int:
    """The dataset's frames per second: ``fps`` or the files' one declared control rate."""
    declared = sorted(set(rates.values()))
    if len(declared) > 1:
        example = {hz: p for p, hz in sorted(rates.items(), reverse=True)}    # a file of each rate
        raise ExportError("input files were recorded at different control rates: "
                          + ", ".join(f"{hz:g} Hz ({p})" for hz, p in sorted(example.items())))
    if fps is None:
        if not declared:
            raise ExportError("no input file declares its control rate (env_args.control_hz); give --fps")
        fps = declared[0]
    elif declared and float(fps) != declared[0]:
        p = next(iter(sorted(rates)))
        raise ExportError(f"--fps {fps:g} disagrees with the recorded control rate {declared[0]:g} Hz ({p})")
    if not float(fps).is_integer() or fps <= 0:
        raise ExportError(f"LeRobot needs a positive whole number of frames per second, got {fps:g}")
    return int(fps)


# ----------------------------------------------------------------------------- writing
def _next_file(chunk: int, file: int, chunks_size: int) -> tuple[int, int]:
    return (chunk + 1, 0) if file == chunks_size - 1 else (chunk, file + 1)


def assign_files(sizes_mb: Sequence[float], limit_mb: float, chunks_size: int) -> list[tuple[int, int]]:
    """(chunk_index, file_index) of each item, in order: an item starts a new file when the
    current one holds something and adding the item would reach ``limit_mb``."""
    out, chunk, file, acc, held = [], 0, 0, 0.0, 0
    for s in sizes_mb:
        if held and acc + s >= limit_mb:
            chunk, file = _next_file(chunk, file, chunks_size)
            acc, held = 0.0, 0
        out.append((chunk, file))
        acc += s
        held += 1
    return out


def _groups(assignment: list[tuple[int, int]]):
    """((chunk, file), [item indices]) in file order."""
    for cf, items in itertools.groupby(range(len(assignment)), key=lambda i: assignment[i]):
        yield cf, list(items)


def _data_schema():
    import pyarrow as pa
    return pa.schema([("observation.state", pa.list_(pa.float32(), STATE_DIM)),
                      ("action", pa.list_(pa.float32(), ACTION_DIM)),
                      ("timestamp", pa.float32())] + [(k, pa.int64()) for k in FRAME_INT_FEATURES])


def _frame_table(cols: dict[str, np.ndarray]):
    """One episode's frame rows; ``cols`` holds observation.state (T, 14) float32,
    action (T, 7) float32, timestamp (T,) float32 and the int64 (T,) index columns."""
    import pyarrow as pa
    arrays = []
    for f in _data_schema():
        v = cols[f.name]
        if pa.types.is_fixed_size_list(f.type):
            arrays.append(pa.FixedSizeListArray.from_arrays(pa.array(v.reshape(-1), pa.float32()), f.type.list_size))
        else:
            arrays.append(pa.array(v, f.type))
    return pa.Table.from_arrays(arrays, schema=_data_schema())


def _write_json(path: Path, obj) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", encoding="utf-8") as fh:
        fh.write(json.dumps(obj, indent=4, ensure_ascii=False) + "\n")


def _stats_json(stats: dict[str, dict[str, np.ndarray]]) -> dict:
    return {k: {s: np.asarray(v).tolist() for s, v in st.items()} for k, st in stats.items()}


def _features(fps: int, shapes: dict[str, tuple]) -> dict:
    feats = {}
    for key, (H, W, C) in shapes.items():
        feats[key] = {"dtype": "video", "shape": [H, W, C], "names": ["height", "width", "channels"],
                      "info": {"video.height": H, "video.width": W, "video.codec": VIDEO_CODEC,
                               "video.pix_fmt": PIX_FMT, "video.is_depth_map": False, "video.fps": fps,
                               "video.channels": C, "has_audio": False}}
    feats["observation.state"] = {"dtype": "float32", "shape": [STATE_DIM],
                                  "names": [n for k in STATE_KEYS for n in STATE_NAMES[k]], "fps": fps}
    feats["action"] = {"dtype": "float32", "shape": [ACTION_DIM], "names": list(ACTION_NAMES), "fps": fps}
    feats["timestamp"] = {"dtype": "float32", "shape": [1], "names": None, "fps": fps}
    for k in FRAME_INT_FEATURES:
        feats[k] = {"dtype": "int64", "shape": [1], "names": None, "fps": fps}
    return feats


def _write_tasks(path: Path, tasks: list[str]) -> None:
    """``meta/tasks.parquet`` as LeRobot's ``pd.read_parquet`` expects it: index = the task
    text (named "task"), column ``task_index``; the pandas metadata is written by hand so
    that it does not depend on the installed pandas version."""
    import pyarrow as pa
    import pyarrow.parquet as pq
    meta = {"index_columns": ["task"],
            "column_indexes": [{"name": None, "field_name": None, "pandas_type": "unicode",
                                "numpy_type": "object", "metadata": {"encoding": "UTF-8"}}],
            "columns": [{"name": "task_index", "field_name": "task_index", "pandas_type": "int64",
                         "numpy_type": "int64", "metadata": None},
                        {"name": "task", "field_name": "task", "pandas_type": "unicode",
                         "numpy_type": "object", "metadata": None}],
            "attributes": {}}
    schema = pa.schema([("task_index", pa.int64()), ("task", pa.string())],
                       metadata={"pandas": json.dumps(meta)})
    table = pa.Table.from_arrays([pa.array(range(len(tasks)), pa.int64()), pa.array(tasks, pa.string())],
                                 schema=schema)
    path.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(table, path, compression="snappy")


def _card(repo_id: str, info: dict, n_demos: int, n_cps: int) -> str:
    return f"""---
task_categories:
- robotics
tags:
- LeRobot
- ectlab
configs:
- config_name: default
  data_files: data/*/*.parquet
---
# {repo_id}

ectlab demonstrations (scripted expert, MuJoCo) and their equivariant counterparts
(mirrored / shifted scenes, replayed and goal-verified) in the LeRobot dataset format
{info['codebase_version']}: {info['total_episodes']} episodes ({n_demos} originals, {n_cps} counterparts),
{info['total_frames']} frames at {info['fps']} fps, {info['total_tasks']} instructions.

```python
from lerobot.datasets.lerobot_dataset import LeRobotDataset
ds = LeRobotDataset("{repo_id}", root="<this directory>")
```

Per-episode columns `ectlab_*` of `meta/episodes/` say whether an episode is an original or a
counterpart and link each counterpart to its original (`ectlab_counterpart_of`, an
episode_index) and transform (`ectlab_transform`).

[meta/info.json](meta/info.json):
```json
{json.dumps(info, indent=4, ensure_ascii=False)}
```
"""


def _check_out(out: Path) -> None:
    """``out`` may be absent or hold only files of the export layout (an earlier export,
    possibly without its meta/info.json, which Snakemake removes before rerunning a job)."""
    if not out.exists():
        return
    if not out.is_dir():
        raise ExportError(f"the output exists and is not a directory: {out}")
    for p in sorted(out.rglob("*")):
        rel = p.relative_to(out)
        if (p.is_file() or p.is_symlink()) and rel.parts[0] not in ("meta", "data", "videos") \
                and rel != Path("README.md"):
            raise ExportError(f"refusing to replace {out}: it holds {rel}, which is not part of a LeRobot export")


def export_lerobot(demo_paths: Sequence[str | os.PathLike], out: str | os.PathLike,
                   counterpart_paths: Sequence[str | os.PathLike] = (), pair_index: str | os.PathLike | None = None,
                   fps: float | None = None, repo_id: str = DEFAULT_REPO_ID, crf: int = DEFAULT_CRF,
                   chunks_size: int = CHUNKS_SIZE, data_files_size_in_mb: float = DATA_FILES_SIZE_IN_MB,
                   video_files_size_in_mb: float = VIDEO_FILES_SIZE_IN_MB) -> dict:
    """Write the demos of ``demo_paths`` and the counterparts of ``counterpart_paths``
    (linked to their originals by ``pair_index``) as a LeRobot v3.0 dataset in ``out``.

    ``fps`` defaults to the files' recorded control rate (``env_args.control_hz``), which
    it must equal when given.  The dataset is built in ``<out>.partial`` and replaces
    ``out`` (which must be absent or hold nothing but an earlier export) when complete.
    Returns a summary (episodes, originals, counterparts, frames, tasks, fps, out).
    """
    if not demo_paths:
        raise ExportError("no demo files given")
    if not re.fullmatch(r"[A-Za-z0-9][\w.-]*/[\w.-]+", repo_id):
        raise ExportError(f"repo id must look like 'namespace/name', got {repo_id!r}")
    if counterpart_paths and pair_index is None:
        raise ExportError("counterparts need the pair index (--pair-index) that links them to their originals")
    if chunks_size < 1 or data_files_size_in_mb <= 0 or video_files_size_in_mb <= 0:
        raise ExportError("chunks_size and the file size limits must be positive")
    if not 0 <= int(crf) <= 51:
        raise ExportError(f"the x264 rate factor must be in 0..51, got {crf}")
    out = Path(out)
    _check_out(out)
    demos, rates = _scan_files([str(p) for p in demo_paths], "demo")
    cps, cp_rates = _scan_files([str(p) for p in counterpart_paths], "counterpart")
    shared = sorted({e.real for e in demos} & {e.real for e in cps})
    if shared:
        raise ExportError(f"a file is given both as demos and as counterparts: {shared[0]}")
    fps = _fps({**rates, **cp_rates}, fps)
    if cps:
        _link(demos, cps, str(pair_index))
    episodes = demos + cps
    if not episodes:
        raise ExportError("the input files hold no episodes")
    shapes = episodes[0].image_shapes
    for e in episodes:
        if e.image_shapes != shapes:
            raise ExportError(f"{e.path}: {e.demo} has camera images {e.image_shapes}, but {episodes[0].path}: "
                              f"{episodes[0].demo} has {shapes}; one dataset needs one image size")
    if any(h % 2 or w % 2 for h, w, _ in shapes.values()):
        raise ExportError(f"yuv420p video needs even image sizes, {episodes[0].path} has {shapes}")
    for i, e in enumerate(episodes):
        e.index = i
    for cp in cps:
        cp.source.counterparts.append(cp.index)
    tasks = sorted({e.instruction for e in episodes})
    task_index = {t: i for i, t in enumerate(tasks)}

    tmp = out.with_name(out.name + ".partial")
    if tmp.exists():
        shutil.rmtree(tmp)
    try:
        conv = _convert(episodes, fps, crf, task_index, tmp / "_work")
        data_files = _write_data(tmp, conv.tables, data_files_size_in_mb, chunks_size)
        spans = _write_videos(tmp, conv.videos, [e.length for e in episodes], fps, video_files_size_in_mb,
                              chunks_size)
        shutil.rmtree(tmp / "_work")
        feats = _features(fps, shapes)
        _write_episodes(tmp, episodes, data_files, spans, conv.stats, list(feats), data_files_size_in_mb,
                        chunks_size)
        _write_tasks(tmp / TASKS_PATH, tasks)
        n_frames = sum(e.length for e in episodes)
        stats = {key: image_stats(conv.hists[key], n_frames) for key in CAMERAS}
        stats.update({k: vector_stats(np.concatenate(v)) for k, v in conv.columns.items()})
        _write_json(tmp / STATS_PATH, _stats_json({k: stats[k] for k in feats}))
        info = {"codebase_version": CODEBASE_VERSION, "robot_type": ROBOT_TYPE,
                "total_episodes": len(episodes), "total_frames": n_frames, "total_tasks": len(tasks),
                "chunks_size": int(chunks_size), "data_files_size_in_mb": data_files_size_in_mb,
                "video_files_size_in_mb": video_files_size_in_mb, "fps": fps,
                "splits": {"train": f"0:{len(episodes)}"}, "data_path": DATA_PATH, "video_path": VIDEO_PATH,
                "features": feats}
        _write_json(tmp / INFO_PATH, info)
        (tmp / "README.md").write_text(_card(repo_id, info, len(demos), len(cps)), encoding="utf-8")
        if out.exists():
            shutil.rmtree(out)
        os.replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return {"episodes": len(episodes), "originals": len(demos), "counterparts": len(cps),
            "frames": n_frames, "tasks": len(tasks), "fps": fps, "out": str(out)}


@dataclass
class _Converted:
    """Everything read from the episodes, in episode order."""

    tables: list        # each episode's frame rows (pyarrow Table)
    stats: list         # each episode's {feature: {stat: array}}
    columns: dict       # frame feature -> each episode's values (for the dataset statistics)
    hists: dict         # camera key -> (3, 256) pixel counts over all frames
    videos: dict        # camera key -> each episode's (mp4 path, size in MB)


def _convert(episodes: list[_Episode], fps: int, crf: int, task_index: dict[str, int], work: Path) -> _Converted:
    """Read every episode once: frame rows, per-episode statistics, one mp4 per camera."""
    for key in CAMERAS:
        (work / key).mkdir(parents=True)
    conv = _Converted([], [], {k: [] for k in _data_schema().names}, {k: np.zeros((3, 256), np.int64) for k in CAMERAS},
                      {k: [] for k in CAMERAS})
    start = 0
    with ThreadPoolExecutor(len(CAMERAS)) as pool:          # the cameras encode in parallel
        for path, group in itertools.groupby(episodes, key=lambda e: e.path):
            with open_demo_file(path) as f:
                for e in group:
                    g, T = f["data"][e.demo], e.length
                    try:
                        state = np.concatenate([np.asarray(g["obs"][k][()], np.float32) for k in STATE_KEYS], 1)
                        action = np.asarray(g["actions"][()], np.float32)
                        images = {key: g["obs"][ok][()] for key, ok in CAMERAS.items()}
                    except OSError as err:
                        raise DemoFileError(f"demo file is corrupt: {path}: data/{e.demo} ({err})") from err
                    if not (np.isfinite(state).all() and np.isfinite(action).all()):
                        raise ExportError(f"{path}: data/{e.demo} holds non-finite proprio or actions")
                    mp4 = {key: work / key / f"{e.index:06d}.mp4" for key in CAMERAS}
                    jobs = [pool.submit(encode_video, images[key], mp4[key], fps, crf) for key in CAMERAS]
                    frame_index = np.arange(T, dtype=np.int64)
                    cols = {"observation.state": state, "action": action,
                            "timestamp": (frame_index / fps).astype(np.float32), "frame_index": frame_index,
                            "episode_index": np.full(T, e.index, np.int64),
                            "index": np.arange(start, start + T, dtype=np.int64),
                            "task_index": np.full(T, task_index[e.instruction], np.int64)}
                    st = {}
                    for key in CAMERAS:
                        h = channel_histograms(images[key])
                        conv.hists[key] += h
                        st[key] = image_stats(h, T)
                    for k, v in cols.items():
                        st[k] = vector_stats(v)
                        conv.columns[k].append(v)
                    conv.stats.append(st)
                    conv.tables.append(_frame_table(cols))
                    for job in jobs:
                        job.result()
                    for key in CAMERAS:
                        conv.videos[key].append((mp4[key], mp4[key].stat().st_size / 2**20))
                    start += T
    return conv


def _write_data(root: Path, tables: list, limit_mb: float, chunks_size: int) -> list[tuple[int, int]]:
    """The frame rows, one row group per episode; returns each episode's (chunk, file)."""
    import pyarrow.parquet as pq
    files = assign_files([t.nbytes / 2**20 for t in tables], limit_mb, chunks_size)
    for (c, fi), items in _groups(files):
        p = root / DATA_PATH.format(chunk_index=c, file_index=fi)
        p.parent.mkdir(parents=True, exist_ok=True)
        with pq.ParquetWriter(p, _data_schema(), compression="snappy") as w:
            for i in items:
                w.write_table(tables[i], row_group_size=tables[i].num_rows)
    return files


def _write_videos(root: Path, videos: dict, lengths: list[int], fps: int, limit_mb: float,
                  chunks_size: int) -> dict[str, list[tuple]]:
    """Join each camera's episode mp4s into its files; returns, per camera, each episode's
    (chunk, file, from_timestamp, to_timestamp)."""
    spans = {}
    for key, parts in videos.items():
        files = assign_files([size for _, size in parts], limit_mb, chunks_size)
        spans[key] = [None] * len(parts)
        for (c, fi), items in _groups(files):
            p = root / VIDEO_PATH.format(video_key=key, chunk_index=c, file_index=fi)
            p.parent.mkdir(parents=True, exist_ok=True)
            concat_videos([parts[i][0] for i in items], p)
            n = 0
            for i in items:
                spans[key][i] = (c, fi, n / fps, (n + lengths[i]) / fps)
                n += lengths[i]
            got = video_frame_timestamps(p)
            if len(got) != n or np.abs(got - np.arange(n) / fps).max() > 1e-6:
                raise ExportError(f"{p}: expected {n} frames at k/{fps} s, ffmpeg wrote {len(got)} frames "
                                  "at other times")
    return spans


def _write_episodes(root: Path, episodes: list[_Episode], data_files: list, spans: dict, ep_stats: list,
                    features: list[str], limit_mb: float, chunks_size: int) -> None:
    """``meta/episodes/``: LeRobot's per-episode columns, then the ectlab ones."""
    import pyarrow as pa
    import pyarrow.parquet as pq
    bounds = np.cumsum([0] + [e.length for e in episodes]).tolist()
    cols: dict[str, tuple[list, object]] = {
        "episode_index": ([e.index for e in episodes], pa.int64()),
        "tasks": ([[e.instruction] for e in episodes], pa.list_(pa.string())),
        "length": ([e.length for e in episodes], pa.int64()),
        "data/chunk_index": ([c for c, _ in data_files], pa.int64()),
        "data/file_index": ([f for _, f in data_files], pa.int64()),
        "dataset_from_index": (bounds[:-1], pa.int64()),
        "dataset_to_index": (bounds[1:], pa.int64()),
    }
    for key, sp in spans.items():
        for j, (name, t) in enumerate((("chunk_index", pa.int64()), ("file_index", pa.int64()),
                                       ("from_timestamp", pa.float64()), ("to_timestamp", pa.float64()))):
            cols[f"videos/{key}/{name}"] = ([s[j] for s in sp], t)
    for k in features:
        for s in STAT_KEYS:
            cols[f"stats/{k}/{s}"] = ([st[k][s].tolist() for st in ep_stats], None)     # list types inferred
    n = len(episodes)
    per_row = pa.table({k: pa.array(v, t) for k, (v, t) in cols.items()}).nbytes / n / 2**20
    files = assign_files([per_row] * n, limit_mb, chunks_size)
    src = [e.source for e in episodes]
    cols.update({
        "meta/episodes/chunk_index": ([c for c, _ in files], pa.int64()),
        "meta/episodes/file_index": ([f for _, f in files], pa.int64()),
        "ectlab_source": ([e.kind for e in episodes], pa.string()),
        "ectlab_suite": ([e.suite for e in episodes], pa.string()),
        "ectlab_task": ([e.task for e in episodes], pa.string()),
        "ectlab_file": ([e.file_key for e in episodes], pa.string()),
        "ectlab_demo": ([e.demo for e in episodes], pa.string()),
        "ectlab_source_file": ([s.file_key if s else None for s in src], pa.string()),
        "ectlab_source_demo": ([s.demo if s else None for s in src], pa.string()),
        "ectlab_counterpart_of": ([s.index if s else -1 for s in src], pa.int64()),
        "ectlab_transform": ([e.transform for e in episodes], pa.string()),
        "ectlab_counterpart_episodes": ([list(e.counterparts) for e in episodes], pa.list_(pa.int64())),
    })
    table = pa.table({k: pa.array(v, t) for k, (v, t) in cols.items()})
    for (c, fi), items in _groups(files):
        p = root / EPISODES_PATH.format(chunk_index=c, file_index=fi)
        p.parent.mkdir(parents=True, exist_ok=True)
        pq.write_table(table.slice(items[0], len(items)), p, compression="snappy")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m ectlab.export.lerobot",
                                 description="Write ectlab demos and counterparts as a LeRobot v3.0 dataset.")
    ap.add_argument("--demos", nargs="+", required=True, help="demo HDF5 files (results/demos/*/*.hdf5)")
    ap.add_argument("--counterparts", nargs="*", default=[],
                    help="counterpart HDF5 files (results/counterparts/*/*.hdf5)")
    ap.add_argument("--pair-index", help="pair index CSV linking counterparts to originals "
                                         "(results/counterparts/pair_index.csv); needed with --counterparts")
    ap.add_argument("--out", required=True, help="dataset directory (replaced if it holds an earlier export)")
    ap.add_argument("--fps", type=float, help="frames per second (default: the files' control rate)")
    ap.add_argument("--repo-id", default=DEFAULT_REPO_ID, help="repo id named in the dataset card")
    ap.add_argument("--crf", type=int, default=DEFAULT_CRF, help="x264 constant rate factor (0..51; lower is finer)")
    ap.add_argument("--chunks-size", type=int, default=CHUNKS_SIZE, help="files per chunk directory")
    ap.add_argument("--data-file-size-mb", type=int, default=DATA_FILES_SIZE_IN_MB)
    ap.add_argument("--video-file-size-mb", type=int, default=VIDEO_FILES_SIZE_IN_MB)
    a = ap.parse_args(argv)
    try:
        summary = export_lerobot(a.demos, a.out, counterpart_paths=a.counterparts, pair_index=a.pair_index,
                                 fps=a.fps, repo_id=a.repo_id, crf=a.crf, chunks_size=a.chunks_size,
                                 data_files_size_in_mb=a.data_file_size_mb,
                                 video_files_size_in_mb=a.video_file_size_mb)
    except (DemoFileError, ExportError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
