"""Opening HDF5 files read-only with an error that names the file (the one opening of the
demo, counterpart and evaluation-episode readers, :mod:`.demos` and :mod:`.episodes`)."""
from __future__ import annotations

import os
from pathlib import Path

import h5py

__all__ = ["open_hdf5"]


def open_hdf5(path: str | os.PathLike, error: type[Exception], what: str) -> h5py.File:
    """Open ``path`` read-only; a missing file, or one h5py cannot open (truncated, corrupt,
    not HDF5), raises ``error`` with a message that calls it ``what`` and names the path."""
    p = Path(path)
    if not p.exists():
        raise error(f"{what} not found: {p}")
    try:
        return h5py.File(p, "r")
    except OSError as e:
        raise error(f"{what} is corrupt or not HDF5: {p} ({e})") from e
