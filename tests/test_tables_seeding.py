"""Markdown table writer and deterministic seed derivation."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pandas as pd

from ectlab.seeding import derive_seed
from ectlab.report.table_writers import to_markdown


def test_to_markdown_layout_and_formatting():
    df = pd.DataFrame(
        {
            "suite": ["spatial", "goal"],
            "task": ["spatial_00", "goal_01"],
            "attempts": np.array([3, 10], dtype=np.int64),
            "success_rate": [2 / 3, 1.0],
            "mean_length": [np.nan, 101.25],
        }
    )
    md = to_markdown(df, floatfmt=".2f")
    lines = md.splitlines()
    assert md.endswith("\n")
    assert len(lines) == 2 + len(df)
    assert lines[0].split("|")[1].strip() == "suite"
    assert len({len(line) for line in lines}) == 1  # columns padded to equal width
    rule = [c.strip() for c in lines[1].strip("|").split("|")]
    assert rule[0].startswith("-") and not rule[0].endswith(":")  # text: left
    assert rule[2].endswith(":")  # numbers: right-aligned
    assert "0.67" in lines[2] and "101.25" in lines[3]
    cells = [c.strip() for c in lines[2].strip("|").split("|")]
    assert cells == ["spatial", "spatial_00", "3", "0.67", ""]  # NaN -> empty


def test_to_markdown_escapes_pipes():
    md = to_markdown(pd.DataFrame({"a": ["x|y"]}))
    assert r"x\|y" in md


def test_derive_seed_is_deterministic_and_distinct():
    a = derive_seed(0, "spatial", "spatial_00")
    assert a == derive_seed(0, "spatial", "spatial_00")
    assert 0 <= a < 2**31
    seeds = {derive_seed(s, suite, f"{suite}_{i:02d}")
             for s in (0, 1) for suite in ("spatial", "object", "goal", "long") for i in range(10)}
    assert len(seeds) == 80


def test_derive_seed_stable_across_processes():
    """Unlike hash(), the seed does not depend on PYTHONHASHSEED."""
    code = "from ectlab.seeding import derive_seed; print(derive_seed(0, 'goal', 'goal_03'))"
    outs = {
        subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       env={**os.environ, "PYTHONHASHSEED": str(h)}, check=True).stdout.strip()
        for h in (1, 2)
    }
    assert outs == {str(derive_seed(0, "goal", "goal_03"))}
