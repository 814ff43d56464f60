"""Object-centric ECT counterparts (ectlab.data.object_centric): the named object moves,
fixtures stay, the pick segment follows, replays are kept only if the goal holds."""
import json

import h5py
import numpy as np
import pandas as pd
import pytest

from ectlab.data.demos import generate_demos
from ectlab.data.expert import GRIPPER_CLOSED, GRIPPER_OPEN
from ectlab.data.object_centric import (ObjectCentric, Placement, build_object_counterparts, draw_scene,
                                        named_object, pick_segment)
from ectlab.eval.cells.swap import SPATIAL_MARGIN, referent_goals
from ectlab.tasks.spec import sample_scene
from ectlab.tasks.suites import get_task
from ectlab.tasks.validity import invalid_reason


def _pos(scene, name):
    return np.asarray(next(x.pos for x in (*scene.fixtures, *scene.objects) if x.name == name), dtype=float)


def test_named_object_only_for_single_pick_and_place():
    assert named_object([("on", "bowl", "plate")]) == "bowl"
    assert named_object([("in", "cube", "basket")]) == "cube"
    assert named_object([("open", "cabinet")]) is None
    assert named_object([("at", "cube", "table_center")]) is None
    assert named_object([("in", "cube", "basket"), ("in", "can", "basket")]) is None


def test_pick_segment_ends_with_the_lift_after_the_grasp():
    g = [GRIPPER_OPEN, GRIPPER_OPEN, GRIPPER_CLOSED, GRIPPER_CLOSED, GRIPPER_CLOSED, GRIPPER_CLOSED,
         GRIPPER_OPEN, GRIPPER_OPEN]
    wps = np.zeros((8, 12))
    wps[:, 7] = g
    assert pick_segment(wps) == slice(0, 4)
    with pytest.raises(ValueError, match="no grasp"):
        pick_segment(np.zeros((3, 12)) + np.array([0] * 7 + [GRIPPER_OPEN] + [0] * 4))


def test_placement_moves_only_the_pick_segment():
    spec = get_task("goal", "goal_01")
    scene = sample_scene(spec, np.random.default_rng(0))
    wps = np.arange(8 * 12, dtype=float).reshape(8, 12) / 100.0
    wps[:, 7] = [GRIPPER_OPEN, GRIPPER_OPEN, GRIPPER_CLOSED, GRIPPER_CLOSED, GRIPPER_CLOSED, GRIPPER_CLOSED,
                 GRIPPER_OPEN, GRIPPER_OPEN]
    out = Placement(ObjectCentric("object_shift"), scene, "bowl", np.array([0.1, -0.05])).waypoints(wps)
    np.testing.assert_allclose(out[:4, :2] - wps[:4, :2], [[0.1, -0.05]] * 4)
    np.testing.assert_array_equal(out[4:], wps[4:])          # the place segment is fixture-relative
    np.testing.assert_array_equal(out[:, 2:], wps[:, 2:])     # heights, orientation, gripper, timing


@pytest.mark.parametrize("others", ["fixed", "shuffle"])
@pytest.mark.parametrize("suite,task", [("goal", "goal_01"), ("goal", "goal_04"), ("spatial", "spatial_00"),
                                        ("spatial", "spatial_01")])
def test_drawn_scenes_keep_fixtures_and_the_distances(suite, task, others):
    spec = get_task(suite, task)
    c = ObjectCentric("oc", min_shift=0.08, keep_away=0.06, others=others)
    obj = spec.goals[0][1]
    for k in range(8):
        source = sample_scene(spec, np.random.default_rng(k))
        drawn = draw_scene(c, spec, source, spec.goals, np.random.default_rng(100 + k))
        assert drawn is not None
        scene, name, delta = drawn
        assert name == obj
        np.testing.assert_allclose(_pos(scene, obj) - _pos(source, obj), delta)
        assert np.linalg.norm(delta) >= 0.08
        for f0, f1 in zip(source.fixtures, scene.fixtures):      # fixtures never move
            assert f0 == f1
        for x in (*spec.fixtures, *spec.objects):                  # never in another item's slot
            if x.name != obj:
                assert np.linalg.norm(_pos(scene, obj) - np.asarray(x.pos)) >= 0.06
        moved = [o.name for o0, o in zip(source.objects, scene.objects) if o0.pos != o.pos]
        if others == "fixed":
            assert moved == [obj]
        assert invalid_reason(scene, spec.goals) is None or invalid_reason(scene, spec.goals).endswith(
            "outside the workspace")
        if suite == "spatial":                  # the relation still names the moved bowl
            goals, margin = referent_goals(spec, scene)
            assert goals[0][1] == obj and margin >= SPATIAL_MARGIN


def test_draws_are_seeded():
    spec = get_task("goal", "goal_02")
    c = ObjectCentric("oc", others="shuffle")
    source = sample_scene(spec, np.random.default_rng(3))
    a = draw_scene(c, spec, source, spec.goals, np.random.default_rng(7))
    b = draw_scene(c, spec, source, spec.goals, np.random.default_rng(7))
    assert a[0] == b[0]
    np.testing.assert_array_equal(a[2], b[2])


def test_impossible_constraints_give_no_scene():
    spec = get_task("goal", "goal_01")
    source = sample_scene(spec, np.random.default_rng(0))
    c = ObjectCentric("oc", keep_away=0.2, max_draws=50)     # no table spot is 20 cm from every slot
    assert draw_scene(c, spec, source, spec.goals, np.random.default_rng(0)) is None
    assert draw_scene(ObjectCentric("oc"), get_task("goal", "goal_00"), source, [("open", "cabinet")],
                      np.random.default_rng(0)) is None


def test_config_entry_round_trip_and_errors():
    c = ObjectCentric.from_dict({"name": "object_shuffle", "copies": 2, "others": "shuffle"})
    assert c.copies == 2 and c.others == "shuffle" and c.min_shift == 0.08
    with pytest.raises(ValueError, match="unknown field"):
        ObjectCentric.from_dict({"name": "x", "mirror": "y"})
    with pytest.raises(ValueError, match="others"):
        ObjectCentric("x", others="swap")


def test_built_counterparts_are_replayed_successes(tmp_path):
    """Real replays: every kept counterpart is a demo in which the named object starts
    elsewhere, the fixtures where the source had them, and the goal held at the end."""
    demo = tmp_path / "goal_01.hdf5"
    generate_demos(out_path=str(demo), suite="goal", task="goal_01", n_demos=2, max_attempts=6, seed=1,
                   layout_noise=0.02, waypoint_noise=0.005, image_size=32, control_hz=20, physics_dt=0.002)
    out, pairs, summ = tmp_path / "oc.hdf5", tmp_path / "oc_pairs.csv", tmp_path / "oc_summary.json"
    cs = [ObjectCentric("object_shift", copies=1), ObjectCentric("object_shuffle", copies=2, others="shuffle")]
    r = build_object_counterparts(str(demo), str(out), str(pairs), str(summ), cs, 32, 20, 0.002, seed=0)
    counts = r["counts"]
    assert counts["object_shift"]["attempted"] == 2 and counts["object_shuffle"]["attempted"] == 4
    kept = sum(c["kept"] for c in counts.values())
    assert kept >= 4                                      # the construction mostly replays
    df = pd.read_csv(pairs)
    assert len(df) == kept and set(df["transform"]) <= {"object_shift", "object_shuffle"}
    with h5py.File(out) as f, h5py.File(demo) as src:
        for name in f["data"]:
            g = f["data"][name]
            s = src["data"][g.attrs["source_demo"]]
            sc, cs_ = json.loads(s.attrs["layout"]), json.loads(g.attrs["layout"])
            for fx in ("cabinet", "plate", "basket"):
                assert sc[fx] == cs_[fx]
            assert np.hypot(*np.subtract(sc["bowl"][:2], cs_["bowl"][:2])) >= 0.08
            assert g.attrs["instruction"] == s.attrs["instruction"]
            assert g["actions"].shape[1] == 7 and len(g["actions"]) == len(g["obs/agentview_rgb"])
    again = tmp_path / "again.hdf5"
    build_object_counterparts(str(demo), str(again), str(tmp_path / "p2.csv"), str(tmp_path / "s2.json"), cs,
                              32, 20, 0.002, seed=0)
    with h5py.File(out) as a, h5py.File(again) as b:          # deterministic
        assert list(a["data"]) == list(b["data"])
        for name in a["data"]:
            np.testing.assert_array_equal(a["data"][name]["actions"][()], b["data"][name]["actions"][()])


def test_not_applicable_task_writes_empty_outputs(tmp_path):
    demo = tmp_path / "goal_00.hdf5"
    generate_demos(out_path=str(demo), suite="goal", task="goal_00", n_demos=1, max_attempts=4, seed=1,
                   layout_noise=0.02, waypoint_noise=0.005, image_size=32, control_hz=20, physics_dt=0.002)
    r = build_object_counterparts(str(demo), str(tmp_path / "o.hdf5"), str(tmp_path / "p.csv"),
                                  str(tmp_path / "s.json"), [ObjectCentric("object_shift")], 32, 20, 0.002, seed=0)
    assert r["applicable"] is False and r["counts"]["object_shift"]["attempted"] == 0
    assert len(pd.read_csv(tmp_path / "p.csv")) == 0
