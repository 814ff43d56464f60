"""Atomic writes: a file appears under its name complete or not at all.

Every writer of a workflow output writes to ``<name>.partial`` (or another temporary name
beside the target) and renames it over the target with :func:`os.replace` when done, so a
killed job never leaves a truncated file under the real name.  :func:`atomic_path` is that
pattern; :func:`atomic_write_text` / :func:`atomic_write_bytes` / :func:`atomic_write_json`
are the one-line cases.
"""
from __future__ import annotations

import json
import os
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

PARTIAL = ".partial"


def partial_path(path: str | os.PathLike, suffix: str = PARTIAL) -> Path:
    """The temporary name of ``path``: ``<name><suffix>`` in the same folder."""
    path = Path(path)
    return path.with_name(path.name + suffix)


@contextmanager
def atomic_path(path: str | os.PathLike, suffix: str = PARTIAL) -> Iterator[Path]:
    """Yield the temporary path (:func:`partial_path`) to write; when the block ends without
    an exception, rename it over ``path`` (``os.replace``).  On an exception nothing is
    renamed and the temporary file is left as it is (as a killed job leaves it)."""
    tmp = partial_path(path, suffix)
    yield tmp
    os.replace(tmp, path)


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically; returns the path."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)
    return Path(path)


def atomic_write_text(path: str | os.PathLike, text: str, encoding: str | None = None) -> Path:
    """Write ``text`` to ``path`` atomically; returns the path."""
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding=encoding)
    return Path(path)


def atomic_write_json(path: str | os.PathLike, obj, **dump_kw) -> Path:
    """``json.dumps(obj, **dump_kw)`` plus a newline, written to ``path`` atomically."""
    return atomic_write_text(path, json.dumps(obj, **dump_kw) + "\n")
