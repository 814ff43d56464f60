"""Perturbation cells: what each changes, the delivered-instruction rule, episode storage."""
import numpy as np
import pytest

from ectlab.eval import cells as C
from ectlab.eval import instruction_grammar as lang
from ectlab.sim.env import ManipulationEnv
from ectlab.tasks.suites import SUITES, all_tasks, get_task

ONE_PER_SUITE = {"spatial": "spatial_03", "object": "object_00", "goal": "goal_03", "long": "long_02"}


def _ep(suite, task, cell, n=1, seed=0, **kw):
    return C.make_episodes(suite, task, cell, n, seed, image_size=32, **kw)


def _positions(scene):
    return {x.name: tuple(x.pos) for x in (*scene.fixtures, *scene.objects)}


def test_training_wording_reproduces_every_instruction():
    for t in all_tasks():
        scene = C.base_scene(t, 0, 0)
        assert lang.render_instruction(t.goals, lang.noun_phrases(t), scene, lang.SUITE_STYLE[t.suite]) == t.instruction


def test_cells_declare_counterfactual():
    assert C.CELLS == ("id", "sem", "obj", "swap", "task", "env")
    assert {c for c in C.CELLS if C.CELL_INFO[c].counterfactual} == {"swap", "task"}


@pytest.mark.parametrize("suite,task", sorted(ONE_PER_SUITE.items()) + [("spatial", "spatial_00"), ("goal", "goal_00")])
def test_swap_exchanges_positions(suite, task):
    base = _ep(suite, task, "id", n=2)
    for b, s in zip(base, _ep(suite, task, "swap", n=2)):
        assert s.info["retry"] == 0 and s.counterfactual
        pa, pb = _positions(b.scene), _positions(s.scene)
        a, c = s.info["swapped"]
        assert pb[a] == pa[c] and pb[c] == pa[a] and pa[a] != pa[c]
        for name in pa:                               # nothing else moved (except relocated objects)
            if name not in (a, c) and name not in s.info["relocated"]:
                assert pb[name] == pa[name]
        assert s.instruction == s.source_instruction == b.instruction
        assert C.invalid_reason(s.scene, s.goals) is None
        assert C.requirement_change(b.goals, b.scene, s.goals, s.scene) >= C.SWAP_MIN_CHANGE
        if suite == "spatial":   # the goal names the bowl the (unchanged) relation now picks
            res = lang.resolve_np(lang.noun_phrases(get_task(suite, task))["bowl_a"], lang.layout(s.scene))
            assert s.goals == (("on", res.name, "plate"),) and res.margin >= C.SPATIAL_MARGIN


def test_obj_changes_appearance_not_type():
    for suite, task in [("spatial", "spatial_03"), ("object", "object_00"), ("long", "long_00")]:
        b, o = _ep(suite, task, "id")[0].scene, _ep(suite, task, "obj")[0].scene
        assert [(x.name, x.type, x.pos) for x in b.objects] == [(x.name, x.type, x.pos) for x in o.objects]
        assert b.fixtures == o.fixtures and b.environment == o.environment
        for x, y in zip(b.objects, o.objects):
            assert x.look != y.look
            assert C.SCALE_RANGE[0] <= y.look.scale <= C.SCALE_RANGE[1]
            assert (x.look.color != y.look.color) or (y.look.texture != "none")
        assert C.invalid_reason(o, ()) is None
    # colours the instruction names are kept: "black bowl", "white mug"
    o = _ep("spatial", "spatial_03", "obj", n=3)
    for e in o:
        looks = {x.name: x.look for x in e.scene.objects}
        assert looks["bowl_a"].color == looks["bowl_b"].color == "black" and looks["mug"].color == "white"
        assert e.instruction == e.source_instruction


def test_task_changes_instruction_and_predicate():
    for suite in SUITES:
        for task in (ONE_PER_SUITE[suite], f"{suite}_00"):
            spec = get_task(suite, task)
            texts, goal_sets = C.family_pairs(spec)
            for e in _ep(suite, task, "task", n=3):
                assert e.counterfactual
                assert e.cell_instruction != e.source_instruction and e.cell_instruction not in texts
                assert e.goals != e.source_goals and e.goals not in goal_sets
                if suite == "object":             # a distractor into the basket
                    assert e.goals[0][1] != spec.goals[0][1] and e.goals[0][2] == "basket"
                if suite == "spatial":            # the referred bowl, another destination
                    assert e.goals[0][1] == "bowl_a" and e.goals[0][2] != "plate"
    # task keeps the scene of the paired id episode
    assert [e.scene_json for e in _ep("goal", "goal_01", "task", n=2)] == [e.scene_json for e in _ep("goal", "goal_01", "id", n=2)]


def test_delivered_instruction_rule():
    """LIBERO-PRO issue #14: sem and task deliver their perturbed text, the rest the original."""
    for suite in SUITES:
        task = ONE_PER_SUITE[suite]
        for cell in C.CELLS:
            e = _ep(suite, task, cell)[0]
            if cell in ("sem", "task"):
                assert e.instruction == e.cell_instruction != e.source_instruction
            else:
                assert e.instruction == e.cell_instruction == e.source_instruction
            r = _ep(suite, task, cell, protocol="release")[0]     # the released code's bug
            assert r.instruction == r.source_instruction and r.cell_instruction == e.cell_instruction
            assert r.goals == e.goals
    sem = _ep("object", "object_00", "sem", n=4)
    training = C.all_task_instructions()
    assert all(e.instruction not in training for e in sem)


def test_env_cell_changes_environment_only():
    b, e = _ep("goal", "goal_01", "id")[0].scene, _ep("goal", "goal_01", "env")[0].scene
    assert b.objects == e.objects and b.fixtures == e.fixtures and b.environment != e.environment
    assert C.LIGHT_RANGE[0] - 0.2 <= e.environment.light_intensity <= C.LIGHT_RANGE[1] + 0.2


def test_episodes_deterministic_and_round_trip(tmp_path):
    eps = []
    for cell in C.CELLS:
        eps += _ep("long", "long_01", cell, n=2, seed=5)
    again = []
    for cell in C.CELLS:
        again += _ep("long", "long_01", cell, n=2, seed=5)
    assert eps == again
    assert _ep("long", "long_01", "id", n=1, seed=6)[0].scene_json != eps[0].scene_json
    p = C.save_episodes(tmp_path / "long" / "mixed.hdf5", eps)
    back = C.load_episodes(p)
    assert back == eps and back[3].goals == eps[3].goals and isinstance(back[0].goals[0], tuple)
    # the stored state is the state after reset
    e = back[-1]
    env = ManipulationEnv(e.scene, 32, render=False)
    env.reset()
    np.testing.assert_array_equal(env.get_state(), e.init_state)
    # one file per suite and cell
    f = C.write_cell_file(tmp_path, "object", "swap", 1, 0, tasks=["object_00", "object_01"], image_size=32)
    assert f == C.episode_file(tmp_path, "object", "swap")
    assert [(e.task, e.cell) for e in C.load_episodes(f)] == [("object_00", "swap"), ("object_01", "swap")]


def test_missing_or_corrupt_episode_file_names_path(tmp_path):
    with pytest.raises(C.EpisodeFileError, match="nope.hdf5"):
        C.load_episodes(tmp_path / "nope.hdf5")
    bad = tmp_path / "bad.hdf5"
    bad.write_bytes(b"not hdf5")
    with pytest.raises(C.EpisodeFileError, match="bad.hdf5"):
        C.load_episodes(bad)
