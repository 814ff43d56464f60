"""Reading demo and counterpart files (the layout is documented in :mod:`ectlab.data.demos`;
a counterpart file has the same layout plus ``source_file`` / ``transforms`` file attributes
and ``source_demo`` / ``transform`` demo attributes, see :mod:`ectlab.data.counterparts`)."""
from __future__ import annotations

import os
from pathlib import Path
from typing import Iterator

import h5py

from .attrs import json_attr
from .hdf5 import open_hdf5

__all__ = ["DemoFileError", "open_demo_file", "open_counterpart_file", "demo_sort_key", "demo_names",
           "iter_demos", "load_scene", "demo_layout"]


class DemoFileError(RuntimeError):
    """A demo file is missing, truncated or not in the expected layout (names the path)."""


def open_demo_file(path: str | os.PathLike) -> h5py.File:
    """Open a demo file read-only; a missing, truncated or corrupt file, or one without the
    ``data`` group and file attributes, raises :class:`DemoFileError` naming it."""
    p = Path(path)
    f = open_hdf5(p, DemoFileError, "demo file")
    if "data" not in f or "suite" not in f.attrs:
        f.close()
        raise DemoFileError(f"demo file lacks the 'data' group or file attributes: {p}")
    return f


def open_counterpart_file(path: str | os.PathLike) -> h5py.File:
    """Open a counterpart file (:func:`open_demo_file`, which it must pass, plus the
    ``source_file`` attribute naming the demo file it was made from)."""
    f = open_demo_file(path)
    if "source_file" not in f.attrs:
        f.close()
        raise DemoFileError(f"not a counterpart file (no 'source_file' attribute): {Path(path)}")
    return f


def demo_sort_key(name: str) -> tuple[int, int, str]:
    """Natural order of demo group names: ``demo_2`` before ``demo_10``; names without a
    numeric ``_<i>`` tail after all numbered ones, by name."""
    tail = name.rsplit("_", 1)[-1]
    return (0, int(tail), name) if tail.isdigit() else (1, 0, name)


def demo_names(f: h5py.File) -> list[str]:
    """The demo group names of an open demo / counterpart file, in natural order."""
    return sorted(f["data"].keys(), key=demo_sort_key)


def iter_demos(f: h5py.File) -> Iterator[tuple[str, h5py.Group]]:
    """``(name, group)`` of every demo of an open file, in natural order."""
    data = f["data"]
    for name in demo_names(f):
        yield name, data[name]


def load_scene(grp: h5py.Group):
    """The :class:`ectlab.sim.scene.Scene` a demo (or episode) group stores as JSON."""
    from ..sim.scene import Scene
    return Scene.from_json(grp.attrs["scene"])


def demo_layout(grp: h5py.Group) -> dict | None:
    """The ``layout`` attribute of a demo group (entity -> [x, y, yaw]), decoded; None if absent."""
    return json_attr(grp.attrs.get("layout"))
