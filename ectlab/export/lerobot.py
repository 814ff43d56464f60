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

Code.  This module holds the driver (:func:`export_lerobot`: checks, one pass over the
episodes, then the files) and the command line; the parts are
:mod:`~ectlab.export.lerobot_layout` (path templates, defaults, feature names,
:class:`ExportError`), :mod:`~ectlab.export.lerobot_scan` (reading and checking the input
files, pair-index links, fps), :mod:`~ectlab.export.lerobot_stats` (the statistics),
:mod:`~ectlab.export.lerobot_video` (encoding, joining and timing the mp4 files, on
:mod:`ectlab.io.video`) and :mod:`~ectlab.export.lerobot_write` (file roll-over and every
file written).
"""
from __future__ import annotations

import argparse
import itertools
import json
import os
import re
import shutil
import sys
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from ..io import DemoFileError, open_demo_file
from ..io.video import DEFAULT_CRF
from .lerobot_layout import (CAMERAS, CHUNKS_SIZE, CODEBASE_VERSION, DATA_FILES_SIZE_IN_MB, DATA_PATH, DEFAULT_REPO_ID,
                             INFO_PATH, ROBOT_TYPE, STATE_KEYS, STATS_PATH, TASKS_PATH, VIDEO_FILES_SIZE_IN_MB,
                             VIDEO_PATH, ExportError)
from .lerobot_scan import Episode, dataset_fps, link_counterparts, scan_files
from .lerobot_stats import channel_histograms, image_stats, stats_json, vector_stats
from .lerobot_video import encode_video
from .lerobot_write import (check_out, data_schema, dataset_card, feature_specs, frame_table, write_data,
                            write_episodes, write_json, write_tasks, write_videos)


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
    check_out(out)
    demos, rates = scan_files([str(p) for p in demo_paths], "demo")
    cps, cp_rates = scan_files([str(p) for p in counterpart_paths], "counterpart")
    shared = sorted({e.real for e in demos} & {e.real for e in cps})
    if shared:
        raise ExportError(f"a file is given both as demos and as counterparts: {shared[0]}")
    fps = dataset_fps({**rates, **cp_rates}, fps)
    if cps:
        link_counterparts(demos, cps, str(pair_index))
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
        data_files = write_data(tmp, conv.tables, data_files_size_in_mb, chunks_size)
        spans = write_videos(tmp, conv.videos, [e.length for e in episodes], fps, video_files_size_in_mb,
                             chunks_size)
        shutil.rmtree(tmp / "_work")
        feats = feature_specs(fps, shapes)
        write_episodes(tmp, episodes, data_files, spans, conv.stats, list(feats), data_files_size_in_mb,
                       chunks_size)
        write_tasks(tmp / TASKS_PATH, tasks)
        n_frames = sum(e.length for e in episodes)
        stats = {key: image_stats(conv.hists[key], n_frames) for key in CAMERAS}
        stats.update({k: vector_stats(np.concatenate(v)) for k, v in conv.columns.items()})
        write_json(tmp / STATS_PATH, stats_json({k: stats[k] for k in feats}))
        info = {"codebase_version": CODEBASE_VERSION, "robot_type": ROBOT_TYPE,
                "total_episodes": len(episodes), "total_frames": n_frames, "total_tasks": len(tasks),
                "chunks_size": int(chunks_size), "data_files_size_in_mb": data_files_size_in_mb,
                "video_files_size_in_mb": video_files_size_in_mb, "fps": fps,
                "splits": {"train": f"0:{len(episodes)}"}, "data_path": DATA_PATH, "video_path": VIDEO_PATH,
                "features": feats}
        write_json(tmp / INFO_PATH, info)
        (tmp / "README.md").write_text(dataset_card(repo_id, info, len(demos), len(cps)), encoding="utf-8")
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


def _convert(episodes: list[Episode], fps: int, crf: int, task_index: dict[str, int], work: Path) -> _Converted:
    """Read every episode once: frame rows, per-episode statistics, one mp4 per camera."""
    for key in CAMERAS:
        (work / key).mkdir(parents=True)
    conv = _Converted([], [], {k: [] for k in data_schema().names}, {k: np.zeros((3, 256), np.int64) for k in CAMERAS},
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
                    conv.tables.append(frame_table(cols))
                    for job in jobs:
                        job.result()
                    for key in CAMERAS:
                        conv.videos[key].append((mp4[key], mp4[key].stat().st_size / 2**20))
                    start += T
    return conv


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
