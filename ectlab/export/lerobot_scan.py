"""The LeRobot export's inputs: every demo group of the demo and counterpart HDF5 files
(checked shapes, instruction, declared control rate), in export order; counterparts
linked to their originals through the pair index; the dataset's frames per second."""
from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import h5py
import numpy as np

from ..io import DemoFileError, demo_names, open_demo_file, resolve_pair_path
from ..io import as_str as _str
from .lerobot_layout import ACTION_DIM, CAMERAS, STATE_KEYS, STATE_NAMES, ExportError


@dataclass
class Episode:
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
    source: "Episode | None" = None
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


def _scan_group(f: h5py.File, path: str, name: str, kind: str) -> Episode:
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
    return Episode(kind=kind, path=str(path), real=os.path.realpath(path), file_key=file_key(path), demo=name,
                   suite=_str(g.attrs.get("suite", f.attrs["suite"])),
                   task=_str(g.attrs.get("task", f.attrs.get("task", ""))),
                   instruction=_str(instruction), length=T, image_shapes=shapes, link_attrs=links)


def scan_files(paths: Sequence[str], kind: str) -> tuple[list[Episode], dict[str, float]]:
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


def link_counterparts(demos: list[Episode], cps: list[Episode], pair_index: str) -> None:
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


def dataset_fps(rates: dict[str, float], fps: float | None) -> int:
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
