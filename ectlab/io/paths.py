"""Path resolution shared by the readers of pair indices."""
from __future__ import annotations

import os
from pathlib import Path


def resolve_pair_path(p: str, base: str | os.PathLike) -> str:
    """A pair-index path as written if it exists (or is absolute), else relative to the
    index's directory ``base`` if that exists, else as written."""
    if os.path.exists(p) or os.path.isabs(p):
        return p
    alt = Path(base) / p
    return str(alt) if alt.exists() else p
