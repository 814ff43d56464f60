"""Task specs, the four suites, predicates and the scripted expert on every task."""
import numpy as np
import pytest

from ectlab.data.expert import run_expert
from ectlab.sim.env import ManipulationEnv
from ectlab.tasks import predicates
from ectlab.tasks.spec import SpecError, TaskSpec, sample_scene
from ectlab.tasks.suites import SUITES, all_tasks, get_task, load_suite, task_names


def test_four_suites_of_ten():
    assert SUITES == ("spatial", "object", "goal", "long")
    for s in SUITES:
        assert len(load_suite(s)) == 10
        assert task_names(s)[0] == f"{s}_00"


def test_goal_suite_shares_one_scene():
    goal = load_suite("goal")
    assert len({(t.fixtures, t.objects) for t in goal}) == 1
    assert len({t.instruction for t in goal}) == 10


def test_spatial_has_two_identical_bowls():
    for t in load_suite("spatial"):
        bowls = [o for o in t.objects if o.type == "bowl"]
        assert len(bowls) == 2 and bowls[0].color == bowls[1].color
        assert "black bowl" in t.instruction and t.goals == (("on", "bowl_a", "plate"),)


def test_long_tasks_have_two_stages():
    assert all(len(t.goals) == 2 for t in load_suite("long"))


def test_spec_validation_names_the_problem():
    good = {"suite": "x", "name": "t", "instruction": "put the cube in the basket",
            "fixtures": [{"name": "basket", "type": "basket", "pos": (0.1, 0.1)}],
            "objects": [{"name": "cube", "type": "cube", "pos": (-0.1, 0.0)}],
            "goals": [("in", "cube", "basket")]}
    TaskSpec.from_dict(good)
    with pytest.raises(SpecError, match="unknown type 'teapot'"):
        TaskSpec.from_dict({**good, "objects": [{"name": "cube", "type": "teapot", "pos": (0, 0)}]})
    with pytest.raises(SpecError, match="unknown object 'mug'"):
        TaskSpec.from_dict({**good, "goals": [("in", "mug", "basket")]})
    with pytest.raises(SpecError, match="outside the workspace"):
        TaskSpec.from_dict({**good, "objects": [{"name": "cube", "type": "cube", "pos": (2.0, 0)}]})
    with pytest.raises(SpecError, match="unknown field"):
        TaskSpec.from_dict({**good, "colour": "red"})


def test_layout_noise_is_narrow_and_seeded():
    spec = get_task("object", "object_03")
    a = sample_scene(spec, np.random.default_rng(5))
    b = sample_scene(spec, np.random.default_rng(5))
    assert a == b
    for o, nominal in zip(a.objects, spec.objects):
        assert np.all(np.abs(np.subtract(o.pos, nominal.pos)) <= spec.noise + 1e-12)


@pytest.mark.parametrize("spec", all_tasks(), ids=lambda t: t.name)
def test_predicates_false_at_reset_and_true_after_expert(spec):
    rng = np.random.default_rng([11, len(spec.name), int(spec.name[-2:])])
    scene = sample_scene(spec, rng)
    env = ManipulationEnv(scene, render=False)
    env.reset()
    assert not any(predicates.goal_status(env, spec.goals)), "a goal holds before the robot acts"
    result = run_expert(env, spec.goals, rng, noise=0.005)
    assert result["success"], f"expert failed: {result['goal_status']} after {result['steps']} steps"
    assert predicates.all_hold(env, spec.goals)
