"""Demonstration files: layout, determinism, state/observation agreement, stats table."""
import json
import os

import h5py
import numpy as np
import pytest

from ectlab.data.demos import (DemoFileError, demo_names, demo_stats_table, generate_demos, load_scene,
                          open_demo_file)
from ectlab.data.expert import WAYPOINT_FIELDS
from ectlab.sim.env import ManipulationEnv

ARGS = dict(suite="object", task="object_00", n_demos=2, max_attempts=6, seed=3, layout_noise=0.02,
            waypoint_noise=0.005, image_size=32, control_hz=20, physics_dt=0.002)


@pytest.fixture(scope="module")
def demo_file(tmp_path_factory):
    p = tmp_path_factory.mktemp("demos") / "object_00.hdf5"
    stats = generate_demos(out_path=str(p), **ARGS)
    assert stats["successes"] == 2
    return p


def test_layout_matches_robomimic(demo_file):
    with h5py.File(demo_file, "r") as f:
        assert {"suite", "task", "instruction", "env_args", "total", "attempts", "successes"} <= set(f.attrs)
        env_args = json.loads(f.attrs["env_args"])
        assert env_args["image_size"] == 32 and env_args["control_hz"] == 20
        assert demo_names(f) == ["demo_0", "demo_1"]
        total = 0
        for name in demo_names(f):
            g = f["data"][name]
            T = int(g.attrs["num_samples"])
            total += T
            assert g.attrs["instruction"] == "pick up the cube and place it in the basket"
            assert g["obs/agentview_rgb"].shape == (T, 32, 32, 3) and g["obs/agentview_rgb"].dtype == np.uint8
            assert g["obs/eye_in_hand_rgb"].shape == (T, 32, 32, 3)
            assert g["obs/ee_pos"].shape == (T, 3) and g["obs/ee_quat"].shape == (T, 4)
            assert g["obs/gripper_qpos"].shape == (T, 1) and g["obs/joint_pos"].shape == (T, 6)
            a = g["actions"][()]
            assert a.shape == (T, 7) and np.all(np.abs(a) <= 1.0)
            assert g["states"].shape[0] == T and g["rewards"][-1] == 1 and g["dones"][-1] == 1
            assert g["dones"][()].sum() == 1
            wp = g["path/waypoints"]
            assert wp.shape[1] == len(WAYPOINT_FIELDS)
            assert json.loads(g.attrs["layout"]).keys() >= {"basket", "cube"}
        assert f.attrs["total"] == total


def test_stored_state_reproduces_stored_observation(demo_file):
    with open_demo_file(demo_file) as f:
        g = f["data/demo_1"]
        env = ManipulationEnv(load_scene(g), image_size=32)
        env.reset()
        for t in (0, int(g.attrs["num_samples"]) // 2, int(g.attrs["num_samples"]) - 1):
            env.set_state(g["states"][t])
            obs = env.observe()
            for k in ("agentview_rgb", "eye_in_hand_rgb", "ee_pos", "joint_pos", "gripper_qpos"):
                np.testing.assert_array_equal(obs[k], g[f"obs/{k}"][t], err_msg=f"{k} at step {t}")


def test_same_seed_same_arrays(demo_file, tmp_path, monkeypatch, capsys):
    """Also: the fixture ran with progress reports on, this run with them off (ECTLAB_PROGRESS=0)."""
    p2 = tmp_path / "again.hdf5"
    monkeypatch.setenv("ECTLAB_PROGRESS", "0")
    generate_demos(out_path=str(p2), **ARGS)
    assert capsys.readouterr().err == ""
    with h5py.File(demo_file, "r") as a, h5py.File(p2, "r") as b:
        for name in demo_names(a):
            for key in ("actions", "states", "obs/agentview_rgb", "path/waypoints"):
                np.testing.assert_array_equal(a["data"][name][key][()], b["data"][name][key][()])


_GENERATE = """
import sys
from ectlab.data.demos import generate_demos
args = dict(suite="object", task="object_00", n_demos=2, max_attempts=6, seed=3, layout_noise=0.02,
            waypoint_noise=0.005, image_size=32, control_hz=20, physics_dt=0.002)
if sys.argv[2] == "after_other":
    generate_demos(out_path=sys.argv[1] + ".other", **dict(args, suite="goal", task="goal_01", n_demos=1))
generate_demos(out_path=sys.argv[1], **args)
"""


def test_same_seed_same_bytes_whatever_ran_before(tmp_path):
    """The same arguments give a byte-identical file whether or not the process wrote other
    demos first: the image compression must be deterministic.  (With LZF this failed: liblzf
    leaves its hash table uninitialised, so the bytes depend on the process's history.)"""
    import subprocess
    import sys
    env = dict(os.environ)
    modes = ("first", "first", "first", "after_other")     # LZF differed in 2 of 3 such runs
    for i, mode in enumerate(modes):
        subprocess.run([sys.executable, "-c", _GENERATE, str(tmp_path / f"{i}.hdf5"), mode], check=True, env=env)
    files = {(tmp_path / f"{i}.hdf5").read_bytes() for i in range(len(modes))}
    assert len(files) == 1
    with h5py.File(tmp_path / "0.hdf5", "r") as f:                 # a deterministic codec
        assert {f["data/demo_0"][k].compression for k in ("obs/agentview_rgb", "states")} == {"gzip"}


def test_different_seed_different_layout(demo_file, tmp_path, monkeypatch, capsys):
    p3 = tmp_path / "other.hdf5"
    monkeypatch.setenv("ECTLAB_PROGRESS", "1")
    monkeypatch.setenv("ECTLAB_PROGRESS_INTERVAL", "0")
    generate_demos(out_path=str(p3), **{**ARGS, "seed": 4, "n_demos": 1})
    err = capsys.readouterr().err                     # progress: plain lines on a non-terminal stderr
    assert "\r" not in err and err.endswith("\n") and "demos object/object_00:" in err and "1/1" in err
    with h5py.File(demo_file, "r") as a, h5py.File(p3, "r") as b:
        assert a["data/demo_0"].attrs["layout"] != b["data/demo_0"].attrs["layout"]


def test_stats_table(demo_file):
    df = demo_stats_table([demo_file])
    assert list(df.columns) == ["suite", "task", "attempts", "successes", "success_rate", "mean_length"]
    row = df.iloc[0]
    assert row.successes == 2 and row.attempts >= 2 and 0 < row.success_rate <= 1


def test_missing_and_corrupt_files_are_named(tmp_path):
    with pytest.raises(DemoFileError, match="not found: .*nope.hdf5"):
        open_demo_file(tmp_path / "nope.hdf5")
    bad = tmp_path / "bad.hdf5"
    bad.write_bytes(b"not an hdf5 file")
    with pytest.raises(DemoFileError, match="bad.hdf5"):
        open_demo_file(bad)
