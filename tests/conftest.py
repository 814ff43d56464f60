"""Shared test support: where the workflow tests find Snakemake, and what happens when
they cannot.

The workflow tests (tests/test_workflow.py, tests/test_end_to_end.py) run the
``snakemake`` installed next to the interpreter (or the one ``ECTLAB_SNAKEMAKE`` names).
Without it they are skipped on a workstation, but under ``CI`` (any value but empty,
``0``, ``false`` or ``no``, as CI services set it) they fail: a CI run with the wrong
interpreter must not pass with every fault test gone.
"""
from __future__ import annotations

import os
import shutil
import sys
from pathlib import Path

import pytest


def find_snakemake() -> str | None:
    """``$ECTLAB_SNAKEMAKE`` if set (None unless it is an executable file), else the
    ``snakemake`` next to ``sys.executable`` (None if there is none)."""
    override = os.environ.get("ECTLAB_SNAKEMAKE")
    if override:
        return override if os.path.isfile(override) and os.access(override, os.X_OK) else None
    return shutil.which("snakemake", path=str(Path(sys.executable).parent))


def under_ci() -> bool:
    return os.environ.get("CI", "").strip().lower() not in ("", "0", "false", "no")


def require_snakemake() -> str:
    """The snakemake executable; skips the calling test without one, or fails it under CI."""
    exe = find_snakemake()
    if exe is None:
        where = (f"ECTLAB_SNAKEMAKE={os.environ['ECTLAB_SNAKEMAKE']!r} is not an executable file"
                 if os.environ.get("ECTLAB_SNAKEMAKE") else f"snakemake is not installed next to {sys.executable}")
        if under_ci():
            pytest.fail(f"{where}; the workflow tests cannot run, and under CI that is a failure, not a skip "
                        "(install the project into this interpreter's environment: pip install -c constraints.txt -e '.[test]')",
                        pytrace=False)
        pytest.skip(where)
    return exe


#: modules that start the longest chains of work (the end-to-end smoke run, then the tests
#: that reuse it); run first, so that under pytest-xdist a worker starts them at once and the
#: other modules fill the other cores meanwhile
FIRST = ("test_end_to_end",)


def pytest_collection_modifyitems(session, config, items):
    """Move the :data:`FIRST` modules' tests to the front (a stable sort: every other test keeps
    its order)."""
    items.sort(key=lambda item: 0 if getattr(item.module, "__name__", "") in FIRST else 1)
