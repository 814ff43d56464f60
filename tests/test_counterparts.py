"""ECT data: transforms, replayed counterparts, replay filtering and the pair index."""
import json

import h5py
import numpy as np
import pandas as pd
import pytest

from ectlab.data.counterparts import PAIR_COLUMNS, build_counterparts, load_summaries, merge_pair_indices, yield_table
from ectlab.data.demos import demo_names, generate_demos, load_scene, open_demo_file
from ectlab.data.expert import top_down
from ectlab.sim.env import ManipulationEnv, mat_to_quat, quat_to_mat
from ectlab.tasks.predicates import goal_status
from ectlab.tasks.spec import sample_scene
from ectlab.tasks.suites import get_task
from ectlab.data.transforms import Transform

MIRRORS = [Transform("mirror_x", "x"), Transform("mirror_y", "y"), Transform("mirror_xy", "xy")]


def _scene():
    return sample_scene(get_task("goal", "goal_00"), np.random.default_rng(0))


@pytest.mark.parametrize("t", MIRRORS + [Transform("mx_off", "x", center=(0.03, -0.02))], ids=lambda t: t.name)
def test_mirror_twice_is_identity_on_scenes_and_paths(t):
    scene = _scene()
    twice = t.scene(t.scene(scene))
    for a, b in zip((*scene.fixtures, *scene.objects), (*twice.fixtures, *twice.objects)):
        assert a.name == b.name and a.type == b.type
        np.testing.assert_allclose(a.pos, b.pos, atol=1e-12)
        assert np.cos(a.yaw - b.yaw) == pytest.approx(1.0)
    rng = np.random.default_rng(1)
    wps = np.zeros((5, 12))
    wps[:, :3] = rng.uniform(-0.3, 0.3, (5, 3))
    for k in range(5):
        wps[k, 3:7] = mat_to_quat(top_down(rng.uniform(-np.pi, np.pi)))
    wps[:, 7] = rng.choice([-1.0, 1.0], 5)
    back = t.waypoints(t.waypoints(wps))
    np.testing.assert_allclose(back[:, :3], wps[:, :3], atol=1e-12)
    for k in range(5):
        np.testing.assert_allclose(quat_to_mat(back[k, 3:7]), quat_to_mat(wps[k, 3:7]), atol=1e-9)
    np.testing.assert_array_equal(back[:, 7:], wps[:, 7:])


def test_mirror_maps_points_and_keeps_grasps_top_down():
    y = Transform("mirror_y", "y")
    np.testing.assert_allclose(y.point([0.1, 0.2, 0.3]), [0.1, -0.2, 0.3])
    x = Transform("mirror_x_shift", "x", shift=(0.05, 0.0))
    np.testing.assert_allclose(x.point([0.1, 0.2]), [-0.05, 0.2])
    for t in MIRRORS:
        r = t.rotation(top_down(0.4))
        np.testing.assert_allclose(r[:, 2], [0, 0, -1], atol=1e-12)    # approach axis still down
        assert np.linalg.det(r) == pytest.approx(1.0)
    # a cabinet facing the robot (-x) faces away after a front-back mirror
    assert np.cos(x.yaw(0.0) - np.pi) == pytest.approx(1.0)
    assert y.yaw(0.3) == pytest.approx(-0.3)


def test_robot_base_is_not_transformed():
    scene = _scene()
    a = ManipulationEnv(scene, render=False)
    b = ManipulationEnv(Transform("mirror_xy", "xy").scene(scene), render=False)
    np.testing.assert_array_equal(a.model.body("robot_base").pos, b.model.body("robot_base").pos)


@pytest.mark.parametrize("t", MIRRORS, ids=lambda t: t.name)
def test_transformed_scene_builds_and_predicates_evaluate(t):
    spec = get_task("goal", "goal_05")
    env = ManipulationEnv(t.scene(_scene()), render=False)
    env.reset()
    assert goal_status(env, spec.goals) == [False]
    assert goal_status(env, (("open", "cabinet"),)) == [False]


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    d = tmp_path_factory.mktemp("cp")
    demo = d / "object_00.hdf5"
    generate_demos(out_path=str(demo), suite="object", task="object_00", n_demos=2, max_attempts=6, seed=1,
                   layout_noise=0.02, waypoint_noise=0.005, image_size=32, control_hz=20, physics_dt=0.002)
    ts = [Transform("mirror_y", "y"), Transform("mirror_x_shift", "x", (0.08, 0.0)),
          Transform("off_table", None, (0.0, -0.3))]    # pushes the basket off the workspace
    out = {k: d / f"cp{k}" for k in (".hdf5", "_pairs.csv", "_summary.json")}
    stats = build_counterparts(str(demo), str(out[".hdf5"]), str(out["_pairs.csv"]), str(out["_summary.json"]),
                               ts, 32, 20, 0.002)
    return demo, out, stats, ts


def test_counterparts_replay_and_satisfy_goal(built):
    demo, out, stats, ts = built
    c = stats["counts"]
    assert c["mirror_y"]["kept"] == 2 and c["mirror_y"]["attempted"] == 2
    assert c["off_table"]["kept"] == 0 and c["off_table"]["failed"] == 2    # filtered, counted
    with open_demo_file(out[".hdf5"]) as f, open_demo_file(demo) as src:
        for name in demo_names(f):
            g = f["data"][name]
            assert g.attrs["instruction"] == src.attrs["instruction"]
            assert g.attrs["transform"] in ("mirror_y", "mirror_x_shift")
            # the stored terminal state satisfies the goal in the transformed scene
            env = ManipulationEnv(load_scene(g), image_size=32, render=False)
            env.reset()
            env.set_state(g["states"][-1])
            goals = [tuple(x) for x in json.loads(g.attrs["goals"])]
            env.step(np.r_[np.zeros(6), -1.0])
            assert all(goal_status(env, goals))
            # stored translation is the achieved displacement, not the command
            ee = g["obs/ee_pos"][()]
            a = g["actions"][()]
            np.testing.assert_allclose(a[:-1, :3], np.clip((ee[1:] - ee[:-1]) / 0.02, -1, 1), atol=1e-5)
            assert not np.allclose(a[:, :3], g["commanded_actions"][:, :3])
            np.testing.assert_array_equal(a[:, 3:], g["commanded_actions"][:, 3:])
            # the y-mirror puts the object on the other side of the centre
            if g.attrs["transform"] == "mirror_y":
                s_src = load_scene(src["data"][g.attrs["source_demo"]])
                assert load_scene(g).object("cube").pos[1] == pytest.approx(-s_src.object("cube").pos[1])


class _SceneOnly(Transform):
    """Mirrors the scene but replays the untransformed path: the replay must fail."""

    def waypoints(self, wps):
        return np.array(wps, copy=True)


def test_replay_filter_rejects_a_path_that_does_not_fit_the_scene(built):
    from ectlab.data.counterparts import replay_counterpart
    demo = built[0]
    with open_demo_file(demo) as f:
        g = f["data/demo_0"]
        goals = [tuple(x) for x in json.loads(g.attrs["goals"])]
        ok, *_ = replay_counterpart(g, _SceneOnly("scene_only", "y"), goals, 32, 20, 0.002)
        assert not ok
        ok, *_ = replay_counterpart(g, Transform("mirror_y", "y"), goals, 32, 20, 0.002)
        assert ok


def test_pair_index_matches_files(built):
    demo, out, stats, ts = built
    pairs = merge_pair_indices([out["_pairs.csv"]])
    assert list(pairs.columns) == list(PAIR_COLUMNS)
    assert len(pairs) == sum(v["kept"] for v in stats["counts"].values())
    with h5py.File(demo, "r") as s, h5py.File(out[".hdf5"], "r") as c:
        for row in pairs.itertuples():
            g = c["data"][row.counterpart_demo]
            assert row.source_demo in s["data"]
            assert g.attrs["source_demo"] == row.source_demo and g.attrs["transform"] == row.transform
            assert row.instruction == s.attrs["instruction"] == g.attrs["instruction"]


def test_yield_table_and_summary(built):
    demo, out, stats, ts = built
    df = yield_table(load_summaries([out["_summary.json"]]))
    row = df.set_index("transform").loc["mirror_y"]
    assert row.attempted == 2 and row.kept == 2 and row["yield"] == 1.0
    assert 0 <= row.median_abs_translation_diff < 1 and row.gripper_equal_frac > 0.5
    assert df.set_index("transform").loc["off_table", "yield"] == 0.0
    summary = json.load(open(out["_summary.json"]))
    assert any(f["transform"] == "off_table" for f in summary["failures"])


def test_same_seed_identical_counterparts(built, tmp_path, monkeypatch, capsys):
    """Also: the fixture ran with progress reports on, this run with them off (ECTLAB_PROGRESS=0)."""
    demo, out, stats, ts = built
    again = {k: tmp_path / f"again{k}" for k in (".hdf5", "_pairs.csv", "_summary.json")}
    monkeypatch.setenv("ECTLAB_PROGRESS", "0")
    build_counterparts(str(demo), str(again[".hdf5"]), str(again["_pairs.csv"]), str(again["_summary.json"]),
                       ts[:1], 32, 20, 0.002)
    assert capsys.readouterr().err == ""
    with h5py.File(out[".hdf5"], "r") as a, h5py.File(again[".hdf5"], "r") as b:
        names_a = [n for n in a["data"] if a["data"][n].attrs["transform"] == "mirror_y"]
        for na, nb in zip(sorted(names_a), sorted(b["data"])):
            for key in ("actions", "states", "obs/agentview_rgb"):
                np.testing.assert_array_equal(a["data"][na][key][()], b["data"][nb][key][()])
    assert len(pd.read_csv(again["_pairs.csv"])) == 2


def test_replay_step_cap():
    from ectlab.data.counterparts import MAX_REPLAY_STEPS, replay_step_cap
    assert replay_step_cap(100, 1.5, 50) == 200
    assert replay_step_cap(101, 1.5, 50) == 202            # ceil(151.5) + 50
    assert replay_step_cap(700, 1.5, 50) == MAX_REPLAY_STEPS
    assert replay_step_cap(100, None, 50) == MAX_REPLAY_STEPS


def test_too_small_step_budget_filters_every_replay(built, tmp_path, monkeypatch, capsys):
    """A replay cut off by its step budget does not reach the goal and is filtered out."""
    demo = built[0]
    out = {s: tmp_path / f"cut{s}" for s in (".hdf5", "_pairs.csv", "_summary.json")}
    monkeypatch.setenv("ECTLAB_PROGRESS", "1")
    monkeypatch.setenv("ECTLAB_PROGRESS_INTERVAL", "0")
    stats = build_counterparts(str(demo), str(out[".hdf5"]), str(out["_pairs.csv"]), str(out["_summary.json"]),
                               [Transform("mirror_y", "y")], 32, 20, 0.002, step_factor=0.2, step_margin=0)
    lines = capsys.readouterr().err.splitlines()       # progress: one plain line per replay, no redraws
    assert [ln.split("|")[-1].split()[0] for ln in lines if ln.startswith("counterparts object/object_00:")] \
        == ["0/2", "1/2", "2/2"]
    c = stats["counts"]["mirror_y"]
    assert c["attempted"] == 2 and c["kept"] == 0 and c["failed"] == 2


def test_counterpart_scenes_pass_the_evaluation_validity_check():
    """Goal's x- and xy-mirrors put the cabinet off the table over the arm's home pose and
    are rejected before any replay; the y-mirror and Spatial's mirrors are valid scenes."""
    from ectlab.data.counterparts import scene_invalid_reason
    rng = np.random.default_rng(3)
    goal = get_task("goal", "goal_00")
    for _ in range(5):
        s = sample_scene(goal, rng)
        assert scene_invalid_reason(Transform("mirror_y", "y").scene(s), goal.goals) is None
        for t in (Transform("mirror_x", "x"), Transform("mirror_xy", "xy")):
            assert "cabinet off the table" in scene_invalid_reason(t.scene(s), goal.goals)
        sp = sample_scene(get_task("spatial", "spatial_00"), rng)
        for t in MIRRORS:
            assert scene_invalid_reason(t.scene(sp), get_task("spatial", "spatial_00").goals) is None


def test_default_goal_family_is_the_y_mirror_only():
    from ectlab.config import validate_config
    assert [t["name"] for t in validate_config({})["counterparts"]["transforms"]["goal"]] == ["mirror_y"]
