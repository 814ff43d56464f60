"""The scripted oracle: it reads the delivered text and solves a sample of every cell on every suite."""
import numpy as np
import pytest

from ectlab.eval import cells as C
from ectlab.eval import instruction_grammar as lang
from ectlab.eval.oracle import ParseError, oracle_check, parse_instruction
from ectlab.tasks.suites import all_tasks, get_task


def test_parser_reads_every_cell_text_of_every_task():
    for t in all_tasks():
        base = C.base_scene(t, 0, 0)
        for k, cell in enumerate(C.CELLS):
            p = C.perturb(t, cell, base, np.random.default_rng(k))
            assert tuple(parse_instruction(p.text, lang.layout(p.scene))) == tuple(p.goals), (t.name, cell, p.text)


def test_parser_on_paraphrases_and_relations():
    spec = get_task("spatial", "spatial_08")
    scene = C.base_scene(spec, 0, 0)
    ents = lang.layout(scene)
    for text in ("pick up the black bowl between the plate and the basket and place it on the plate",
                 "grab the black bowl that is between the plate and the basket and put it onto the plate",
                 "move the black bowl between the plate and the basket onto the plate"):
        assert parse_instruction(text, ents) == [("on", "bowl_a", "plate")]
    goal = C.base_scene(get_task("goal", "goal_00"), 0, 0)
    g = lang.layout(goal)
    assert parse_instruction("pull the drawer of the cabinet open", g) == [("open", "cabinet")]
    assert parse_instruction("slide the cube to the middle of the table", g) == [("at", "cube", "table_center")]
    assert parse_instruction("first set the bowl on top of the plate, then move the mug into the basket", g) == [
        ("on", "bowl", "plate"), ("in", "mug", "basket")]
    assert parse_instruction("put both the cube and the can in the basket", g) == [
        ("in", "cube", "basket"), ("in", "can", "basket")]
    assert parse_instruction("open the drawer and then drop the cube into it", g) == [
        ("open", "cabinet"), ("in", "cube", "cabinet")]
    with pytest.raises(ParseError, match="bottle"):
        parse_instruction("put the bottle on the plate", g)
    with pytest.raises(ParseError):
        parse_instruction("pick up the cube", g)


def test_oracle_solves_every_cell_on_every_suite():
    tasks = {"spatial": ["spatial_05"], "object": ["object_03"], "goal": ["goal_00"], "long": ["long_01"]}
    summary, details = oracle_check(n=1, seed=0, tasks=tasks, return_details=True)
    assert list(summary.columns) == ["suite", "cell", "n", "successes", "parsed", "rate"]
    assert len(summary) == 4 * len(C.CELLS)
    assert details["parse_matches"].all()
    bad = details[~details["success"]]
    assert bad.empty, bad[["task", "cell", "instruction"]].to_string()


def test_oracle_gate_names_the_broken_cells():
    import pandas as pd

    from ectlab.eval.pipeline import BrokenCellError, check_oracle
    t = pd.DataFrame({"suite": ["goal", "goal", "spatial"], "cell": ["id", "swap", "task"], "n": [10, 10, 20],
                      "successes": [10, 8, 17], "rate": [1.0, 0.8, 0.85]})
    with pytest.raises(BrokenCellError, match=r"below 90% in: goal/swap 8/10 \(80%\), spatial/task 17/20 \(85%\)"):
        check_oracle(t, 0.9)
    check_oracle(t, 0.8)
