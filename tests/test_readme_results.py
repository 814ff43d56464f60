"""The generated results block (docs/results.md) and README headline: content from the tables, marker
splicing; and the checkout's README against .ci/run, its length and its links."""
import re
from pathlib import Path

import pytest

from ectlab.report.readme_results import (BEGIN, END, FIGURE_DST, HEAD_BEGIN, HEAD_END, ResultsMissing, headline_of, main,
                                   marked_block, results_section, stage_seconds, update_readme)


def _results(tmp_path: Path) -> Path:
    res = tmp_path / "results"
    (res / "tables").mkdir(parents=True)
    for name in ("counterfactual_main", "five_cell", "oracle_check"):
        (res / "tables" / f"{name}.md").write_text(f"| {name} |\n|---|\n| 1 |\n")
    (res / "benchmarks" / "train").mkdir(parents=True)
    for i, s in enumerate((60.0, 120.0)):
        (res / "benchmarks" / "train" / f"m{i}.tsv").write_text("s\th:m:s\tmax_rss\n" + f"{s}\t0:01:00\t10\n")
    (res / "benchmarks" / "embed_instructions.tsv").write_text("s\th:m:s\n30.0\t0:00:30\n")
    return res


def test_layout_study_jobs_are_one_stage(tmp_path):
    bench = tmp_path / "benchmarks"
    for sub, s in (("train", 100.0), ("eval", 20.0)):
        (bench / "layout_study" / sub).mkdir(parents=True)
        (bench / "layout_study" / sub / "m.tsv").write_text(f"s\th:m:s\n{s}\t0:01:00\n")
    assert stage_seconds(bench) == {"layout study (demos, counterparts, training, rollouts)": (2, 120.0)}


def test_section_has_tables_and_stage_times(tmp_path):
    res = _results(tmp_path)
    assert stage_seconds(res / "benchmarks") == {"training": (2, 180.0), "language embeddings": (1, 30.0)}
    text = results_section(res, wall_minutes=41.6)
    assert "**42 minutes**" in text and "| training | 2 | 3.0 |" in text
    for name in ("counterfactual_main", "five_cell", "oracle_check"):
        assert f"| {name} |" in text
    # the headline's heading names the interval the counterfactual table shows: seed-level, not pooled
    heading = next(p for p in text.split("\n\n") if p.startswith("**Counterfactual cells**"))
    assert "seed-level" in heading and "McNemar" in heading and "Newcombe" not in heading


def test_missing_table_is_named(tmp_path):
    res = _results(tmp_path)
    (res / "tables" / "five_cell.md").unlink()
    with pytest.raises(ResultsMissing, match="five_cell.md"):
        results_section(res)


def test_update_replaces_only_the_marked_block(tmp_path):
    readme = tmp_path / "README.md"
    readme.write_text(f"# t\n\nbefore\n\n{BEGIN}\nold\n{END}\n\nafter\n")
    assert update_readme(readme, "new\n")
    assert readme.read_text() == f"# t\n\nbefore\n\n{BEGIN}\nnew\n{END}\n\nafter\n"
    assert not update_readme(readme, "new\n")                 # idempotent
    readme.write_text("# no markers\n")
    with pytest.raises(ValueError, match="markers"):
        update_readme(readme, "x")


def test_headline_is_taken_from_the_block_verbatim(tmp_path):
    res = _results(tmp_path)
    (res / "figures").mkdir()
    (res / "figures" / "cell_success.png").write_bytes(b"png")
    section = results_section(res, wall_minutes=41.6, commit="abc1234", figure_link="cell_success.png")
    head = headline_of(section, "docs/cell_success.png")
    assert head.startswith("Measured wall time") and "**42 minutes**" in head and "`abc1234`" in head
    assert "| counterfactual_main |" in head and "](docs/cell_success.png)" in head
    assert "| training | 2 | 3.0 |" in head
    assert "five_cell" not in head and "oracle_check" not in head
    # every paragraph of the headline but the relinked figure is in the block as it stands
    for para in head.strip().split("\n\n"):
        assert para.replace("](docs/cell_success.png)", "](cell_success.png)") in section


def test_main_writes_the_block_the_headline_and_the_figure(tmp_path):
    res = _results(tmp_path)
    (res / "figures").mkdir()
    (res / "figures" / "cell_success.png").write_bytes(b"png")
    root = tmp_path / "repo"
    (root / "docs").mkdir(parents=True)
    (root / "README.md").write_text(f"# r\n\n{HEAD_BEGIN}\n{HEAD_END}\n\nmore\n")
    (root / "docs" / "results.md").write_text(f"# results\n\n{BEGIN}\n{END}\n\nreading\n")
    assert main(["--results", str(res), "--readme", str(root / "README.md"), "--wall-minutes", "10"]) == 0
    doc = marked_block(root / "docs" / "results.md")
    assert "| five_cell |" in doc and "](cell_success.png)" in doc
    assert marked_block(root / "README.md", HEAD_BEGIN, HEAD_END) == headline_of(doc, "docs/cell_success.png")
    assert (root / "docs" / "cell_success.png").read_bytes() == b"png"
    assert (root / "README.md").read_text().endswith("\n\nmore\n")


# --- the checkout's own README and docs ---------------------------------------------------

ROOT = Path(__file__).resolve().parents[1]


def test_readme_headline_is_the_results_blocks():
    """The README's generated headline is the one docs/results.md's block gives (same run)."""
    block = marked_block(ROOT / "docs" / "results.md")
    assert marked_block(ROOT / "README.md", HEAD_BEGIN, HEAD_END) == headline_of(block, FIGURE_DST)
    assert (ROOT / FIGURE_DST).exists()


def test_ci_runs_the_readme_test_setup_and_command_verbatim():
    readme = (ROOT / "README.md").read_text()
    ci = [ln for ln in (ROOT / ".ci" / "run").read_text().splitlines()
          if ln.strip() and not ln.startswith("#") and not ln.startswith(("set ", "cd "))]
    assert ci == ["python3 -m venv .venv && .venv/bin/pip install -c constraints.txt -e '.[test]' "
                  "&& .venv/bin/python -m pytest -q tests"]
    assert f"```bash\n{ci[0]}\n```" in readme


def test_readme_is_short_and_every_relative_link_resolves():
    assert len((ROOT / "README.md").read_text().splitlines()) <= 200
    files = [ROOT / "README.md", ROOT / "config" / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
    for f in files:
        for target in re.findall(r"\]\(([^)\s]+)\)", f.read_text()):
            if re.match(r"[a-z]+:", target) or target.startswith("#"):
                continue
            path, _, anchor = target.partition("#")
            dest = f.parent / path
            assert dest.exists(), f"{f.relative_to(ROOT)}: link {target} does not resolve"
            if anchor and dest.suffix == ".md":
                assert anchor in _anchors(dest), f"{f.relative_to(ROOT)}: no heading for {target}"
        for anchor in re.findall(r"\]\(#([^)\s]+)\)", f.read_text()):
            assert anchor in _anchors(f), f"{f.relative_to(ROOT)}: no heading for #{anchor}"


def _anchors(md: Path) -> set[str]:
    """GitHub's heading anchors of a Markdown file (lower case, punctuation dropped, spaces to hyphens)."""
    heads = re.findall(r"^#+ (.+)$", re.sub(r"```.*?```", "", md.read_text(), flags=re.S), flags=re.M)
    return {re.sub(r"[^\w\- ]", "", h.strip().lower()).replace(" ", "-") for h in heads}


def test_every_repository_path_the_docs_name_exists():
    """A file of the checkout named in the README or the docs (`ectlab/...py`, `tests/...`, `bench/...`,
    `config/...`, `docs/...`, `workflow/...`, `profiles/...`) exists, so a moved module shows up here."""
    files = [ROOT / "README.md", ROOT / "config" / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
    # a file (with an extension) or a folder (trailing slash); not a Gymnasium id such as ectlab/goal_03-v0
    pattern = r"`((?:ectlab|tests|bench|config|docs|workflow|profiles)/[\w/-]*(?:\.\w+|/))(?:::\w+)?`"
    for f in files:
        for path in re.findall(pattern, f.read_text()):
            assert (ROOT / path).exists(), f"{f.relative_to(ROOT)} names {path}, which does not exist"
