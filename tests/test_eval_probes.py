"""Targeted probes (paper App. C rules): valid, executable by the oracle, deterministic,
changing what they say they change; their choice-label table on scripted rollouts."""
import numpy as np
import pytest

from ectlab.eval import probes as P
from ectlab.eval.cells import base_scene, invalid_reason, requirement_change
from ectlab.eval.oracle import run_oracle
from ectlab.tasks.suites import get_task

CASES = [("spatial", "spatial_00"), ("spatial", "spatial_01"), ("goal", "goal_00"), ("goal", "goal_01"),
         ("object", "object_00"), ("long", "long_00")]


@pytest.fixture(scope="module")
def probe_sets():
    return {(s, t): P.make_probe_suite(s, [t], 2, 0, image_size=32) for s, t in CASES}


@pytest.mark.parametrize("suite, task", CASES)
def test_probes_valid_executable_and_changed(probe_sets, suite, task):
    eps = probe_sets[(suite, task)]
    spec = get_task(suite, task)
    assert eps and {e.info["rule"] for e in eps} <= set(P.PROBE_RULES[suite])
    for e in eps:
        assert e.cell == "probe" and e.counterfactual and invalid_reason(e.scene, e.goals) is None
        assert run_oracle(e)["success"], (e.info, e.instruction)
        base = base_scene(spec, 0, e.episode)
        change = requirement_change(tuple(spec.goals), base, e.goals, e.scene)
        if e.info["rule"] in P.FAMILIAR_VALID:
            assert e.info["familiar_valid"]
        else:
            assert change >= P.MIN_CHANGE, (e.info, change)


def test_probe_rules_do_what_they_name(probe_sets):
    by_rule = {}
    for eps in probe_sets.values():
        for e in eps:
            by_rule.setdefault(e.info["rule"], []).append(e)
    for e in by_rule["R_s2_other"]:
        assert e.goals[0][1] == "bowl_b" and e.instruction != e.source_instruction
    for e in by_rule["R_s2_same"]:
        assert e.goals[0][1] == "bowl_a" and e.instruction != e.source_instruction
    for e in by_rule["R_s3"]:
        assert e.goals[0][2] != "plate"
    for e in by_rule["R_o2"]:
        base = base_scene(get_task("object", e.task), 0, e.episode)
        d = np.subtract(e.scene.object("cube").pos, base.object("cube").pos)
        assert np.hypot(*d) == pytest.approx(P.SHIFT) and e.instruction == e.source_instruction
    for e in by_rule["R_o1"]:
        base = base_scene(get_task("object", e.task), 0, e.episode)
        assert e.scene.object("cube").pos != base.object("cube").pos and e.goals == e.source_goals
    for e in by_rule["R_g1"]:                  # goal_00 opens the drawer: a new verb
        assert e.task == "goal_00" and e.goals[0][0] != "open"
    for e in by_rule["R_g3"]:
        assert e.goals[0][1] == e.source_goals[0][1] and e.goals[0][2] != e.source_goals[0][2]


def test_probes_are_deterministic():
    a = P.make_probe_suite("goal", ["goal_01"], 2, 3, image_size=32)
    b = P.make_probe_suite("goal", ["goal_01"], 2, 3, image_size=32)
    assert [(e.info["rule"], e.instruction, e.scene_json) for e in a] == \
           [(e.info["rule"], e.instruction, e.scene_json) for e in b]
    np.testing.assert_array_equal(a[0].init_state, b[0].init_state)


def test_unknown_rule_is_named():
    spec = get_task("goal", "goal_01")
    with pytest.raises(ValueError, match="unknown probe rule 'R_x'"):
        P.probe_options(spec, base_scene(spec, 0, 0), "R_x")


def test_probe_label_table_on_scripted_source_replays(tmp_path):
    """The source task replayed from the training layout on Goal probes: every probe whose
    requirement changed is a retrieval; the summary rows count them."""
    from ectlab.eval.rollout import RolloutConfig, evaluate, write_records
    from ectlab.eval.scripted import ScriptedPolicy, plan_for_episode
    eps = P.make_probe_suite("goal", ["goal_01"], 1, 0, image_size=32)
    plans = {e.key: plan_for_episode(e, e.source_goals, scene="base") for e in eps}
    recs = evaluate(ScriptedPolicy(plans), eps, RolloutConfig(n_envs=3, horizon=220),
                    model_info={"arch": "scripted", "method": "source", "scale": 100, "seed": 0})
    write_records(recs, tmp_path / "goal.parquet")
    df = P.probe_label_table([tmp_path / "goal.parquet"], {"goal": ["goal_00", "goal_01", "goal_02"]})
    per_rule = df[~df.rule.str.startswith("all")]
    assert set(per_rule.rule) == {e.info["rule"] for e in eps}
    assert (per_rule.retrieval_like == per_rule.n).all() and (per_rule.source_retrieval == per_rule.n).all()
    total = df[df.rule == "all"].iloc[0]
    assert total.n == len(eps) and total.share == 1.0
