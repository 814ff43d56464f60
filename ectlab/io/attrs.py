"""Decoding of HDF5 attributes: h5py returns ``str`` for attributes written as Python
strings but ``bytes`` for fixed-length ones (and for files written by other tools)."""
from __future__ import annotations

import json
from typing import Any

__all__ = ["as_str", "json_attr"]


def as_str(value: Any) -> str:
    """An attribute as text: ``bytes`` decoded as UTF-8, anything else through ``str``."""
    return value.decode() if isinstance(value, bytes) else str(value)


def json_attr(value: Any) -> Any:
    """A JSON-encoded attribute (``str`` or ``bytes``), decoded; ``None`` stays ``None``."""
    return None if value is None else json.loads(as_str(value))
