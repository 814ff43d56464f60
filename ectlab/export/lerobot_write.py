"""Writing the LeRobot export's files: LeRobot's file roll-over rule, the frame parquet
files (one row group per episode), the per-camera mp4 files, ``meta/episodes/``,
``meta/tasks.parquet``, the JSON files and their features, the dataset card, and the
check that an existing output holds nothing but an earlier export."""
from __future__ import annotations

import itertools
import json
from pathlib import Path
from typing import Sequence

import numpy as np

from ..io.video import PIX_FMT
from .lerobot_layout import (ACTION_DIM, ACTION_NAMES, DATA_PATH, EPISODES_PATH, FRAME_INT_FEATURES, STATE_DIM,
                             STATE_KEYS, STATE_NAMES, VIDEO_CODEC, VIDEO_PATH, ExportError)
from .lerobot_scan import Episode
from .lerobot_stats import STAT_KEYS
from .lerobot_video import concat_videos, video_frame_timestamps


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


def data_schema():
    import pyarrow as pa
    return pa.schema([("observation.state", pa.list_(pa.float32(), STATE_DIM)),
                      ("action", pa.list_(pa.float32(), ACTION_DIM)),
                      ("timestamp", pa.float32())] + [(k, pa.int64()) for k in FRAME_INT_FEATURES])


def frame_table(cols: dict[str, np.ndarray]):
    """One episode's frame rows; ``cols`` holds observation.state (T, 14) float32,
    action (T, 7) float32, timestamp (T,) float32 and the int64 (T,) index columns."""
    import pyarrow as pa
    arrays = []
    for f in data_schema():
        v = cols[f.name]
        if pa.types.is_fixed_size_list(f.type):
            arrays.append(pa.FixedSizeListArray.from_arrays(pa.array(v.reshape(-1), pa.float32()), f.type.list_size))
        else:
            arrays.append(pa.array(v, f.type))
    return pa.Table.from_arrays(arrays, schema=data_schema())


def write_json(path: Path, obj) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", encoding="utf-8") as fh:
        fh.write(json.dumps(obj, indent=4, ensure_ascii=False) + "\n")


def feature_specs(fps: int, shapes: dict[str, tuple]) -> dict:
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


def write_tasks(path: Path, tasks: list[str]) -> None:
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


def dataset_card(repo_id: str, info: dict, n_demos: int, n_cps: int) -> str:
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


def check_out(out: Path) -> None:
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

def write_data(root: Path, tables: list, limit_mb: float, chunks_size: int) -> list[tuple[int, int]]:
    """The frame rows, one row group per episode; returns each episode's (chunk, file)."""
    import pyarrow.parquet as pq
    files = assign_files([t.nbytes / 2**20 for t in tables], limit_mb, chunks_size)
    for (c, fi), items in _groups(files):
        p = root / DATA_PATH.format(chunk_index=c, file_index=fi)
        p.parent.mkdir(parents=True, exist_ok=True)
        with pq.ParquetWriter(p, data_schema(), compression="snappy") as w:
            for i in items:
                w.write_table(tables[i], row_group_size=tables[i].num_rows)
    return files


def write_videos(root: Path, videos: dict, lengths: list[int], fps: int, limit_mb: float,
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


def write_episodes(root: Path, episodes: list[Episode], data_files: list, spans: dict, ep_stats: list,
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
