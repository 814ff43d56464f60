"""ectlab.report.registry: one registry of every stage's tables and figures, used by the workflow."""

import re
import shutil
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

from ectlab.report import figures as F
from ectlab.report import records as R
from ectlab.report import tables as T
from ectlab.report.registry import ARTIFACTS, artifact, paper_figures, paper_tables, resolve

REPO = Path(__file__).resolve().parents[1]


def test_every_artifact_has_a_caption_a_builder_and_its_own_files():
    seen = set()
    for a in ARTIFACTS.values():
        assert (REPO / "workflow" / "report" / a.caption).is_file(), a.name
        assert callable(resolve(a.builder)), a.builder
        assert a.files and not (set(a.files.values()) & seen), a.name
        seen |= set(a.files.values())
    assert {a.stage for a in ARTIFACTS.values()} == {1, 2, 3, 4, 5, 6, 7, 8}
    with pytest.raises(KeyError, match="unknown table or figure 'nope'"):
        artifact("nope")


def test_the_paper_modules_read_the_registry():
    assert list(T.TABLES) == [a.name for a in paper_tables()]
    assert F.FIGURES == tuple(a.name for a in paper_figures())
    for a in paper_tables():
        assert T.TABLES[a.name][0] is resolve(a.builder) and T.TABLES[a.name][1] is resolve(a.display)


def test_every_table_and_figure_path_in_the_rules_is_registered():
    registered = {p for a in ARTIFACTS.values() for p in a.files.values()}
    text = "\n".join(p.read_text() for p in (REPO / "workflow" / "rules").glob("*.smk"))
    literal = set(re.findall(r"results/(?:tables|figures)/[\w.]+", text)) - {"results/tables/provenance.json"}
    assert literal <= registered, literal - registered


def test_dry_run_plans_every_registered_rule_and_file(tmp_path):
    from conftest import require_snakemake
    exe = require_snakemake()                # skipped without snakemake; a failure under CI
    for item in ("Snakefile", "workflow", "config"):
        (shutil.copytree if (REPO / item).is_dir() else shutil.copy)(REPO / item, tmp_path / item)
    files = [p for a in ARTIFACTS.values() for p in a.files.values()]
    res = subprocess.run([exe, "-n", *files, "--configfile", "config/smoke.yaml"], cwd=tmp_path,
                         capture_output=True, text=True, timeout=300)
    out = res.stdout + res.stderr
    assert res.returncode == 0, out
    for a in ARTIFACTS.values():
        assert re.search(rf"^(?:local)?rule {a.rule}:", out, re.M), a.rule


def _labels(tmp_path):
    rows = []
    for i, lab in enumerate(["correct"] * 6 + ["source_retrieval"] * 3 + ["collapse"]):
        rows.append({"arch": "prefix", "method": "standard", "scale": 100, "seed": i % 2, "suite": "spatial",
                     "task": "spatial_00", "cell": "swap", "episode": i, "success": lab == "correct",
                     "coarse_label": lab})
    p = tmp_path / "labels.parquet"
    pd.DataFrame(rows).to_parquet(p)
    return p


def test_label_shares_are_one_computation_and_honour_alpha(tmp_path):
    from ectlab.eval.pipeline import label_share_table
    p = _labels(tmp_path)
    stage4 = label_share_table([p]).set_index("label")
    paper = T.label_shares(R.read_labels([p])).set_index("label")
    for lab in stage4.index:
        for c in ("k", "n", "share", "lo", "hi"):
            assert stage4.loc[lab, c] == pytest.approx(paper.loc[lab, c], abs=1e-4), (lab, c)
    assert paper.loc["retrieval_like", "k"] == 3 and stage4.loc["correct", "share"] == 0.6
    wide, narrow = label_share_table([p], alpha=0.01), label_share_table([p], alpha=0.2)
    assert (wide.hi - wide.lo > narrow.hi - narrow.lo).all()
