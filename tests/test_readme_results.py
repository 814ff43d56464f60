"""The generated README results section: content from the tables, marker splicing."""
from pathlib import Path

import pytest

from ectlab.readme_results import BEGIN, END, ResultsMissing, results_section, stage_seconds, update_readme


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
