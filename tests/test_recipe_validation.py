"""Recipe knobs (proprio features, 6-D rotation, CoordConv, colour jitter, camera dropout,
DART), the held-out split and the offline validation metrics (branch accuracy, image
reliance, vision probe)."""
from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
import torch

from ectlab.data.expert import dart_perturb
from ectlab.policy import PolicyConfig, make_policy
from ectlab.policy.layers import proprio_features, quat_to_rot6d
from ectlab.training import TrainConfig, debug_config, train
from ectlab.training.augment import camera_dropout, color_jitter
from ectlab.training.subsets import heldout_split, write_subsets
from ectlab.training.synthetic import write_mirrored_counterparts, write_synthetic_demos
from ectlab.training.validation import build_validation_set, validate

torch.set_num_threads(1)
INSTR = ["put the red block on the plate", "open the top drawer"]


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    d = tmp_path_factory.mktemp("val")
    a = write_synthetic_demos(d / "task_a.hdf5", 6, 12, 32, task="task_a", instruction=INSTR[0], seed=1)
    b = write_synthetic_demos(d / "task_b.hdf5", 6, 10, 32, task="task_b", instruction=INSTR[1], seed=2)
    pa = write_mirrored_counterparts(a, d / "task_a_cp.hdf5")
    pb = write_mirrored_counterparts(b, d / "task_b_cp.hdf5")
    pd.concat([pa, pb]).to_csv(d / "pairs.csv", index=False)
    rng = np.random.default_rng(0)
    emb = {s: rng.normal(size=384).astype(np.float32) for s in INSTR}
    return d, [str(a), str(b)], emb


# ----------------------------------------------------------------------------- features
def test_rot6d_matches_mujoco_and_ignores_quaternion_sign():
    import mujoco                       # after ectlab.sim has chosen the GL backend
    rng = np.random.default_rng(0)
    q = rng.normal(size=(20, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    r6 = quat_to_rot6d(torch.as_tensor(q)).numpy()
    for qi, ri in zip(q, r6):
        m = np.zeros(9)
        mujoco.mju_quat2Mat(m, qi)
        m = m.reshape(3, 3)
        np.testing.assert_allclose(ri, np.concatenate([m[:, 0], m[:, 1]]), atol=1e-9)
    np.testing.assert_allclose(quat_to_rot6d(torch.as_tensor(-q)).numpy(), r6, atol=1e-12)
    np.testing.assert_allclose(quat_to_rot6d(torch.tensor([[1.0, 0, 0, 0]])).numpy(), [[1, 0, 0, 0, 1, 0]])


def test_proprio_features_select_and_order():
    raw = torch.arange(14, dtype=torch.float32)[None].repeat(2, 1)
    norm = raw * 10
    f = proprio_features(raw, norm, ("gripper_qpos", "ee_pos"))
    assert f.tolist()[0] == [70.0, 0.0, 10.0, 20.0]
    assert proprio_features(raw, norm, ()).shape == (2, 1)
    with pytest.raises(ValueError, match="proprio_features"):
        PolicyConfig(proprio_features=("ee_pos", "velocity"))
    cfg = PolicyConfig(proprio_features=("ee_pos", "ee_rot6d"))
    assert cfg.proprio_feature_dim == 9
    assert PolicyConfig.from_dict(cfg.to_dict()) == cfg


def _batch(b=3, size=32, seed=0):
    g = torch.Generator().manual_seed(seed)
    return {"agentview_rgb": torch.randint(0, 255, (b, size, size, 3), generator=g, dtype=torch.uint8),
            "eye_in_hand_rgb": torch.randint(0, 255, (b, size, size, 3), generator=g, dtype=torch.uint8),
            "proprio": torch.randn(b, 14, generator=g), "lang_emb": torch.randn(b, 384, generator=g)}


@pytest.mark.parametrize("arch", ["prefix", "cross"])
def test_gripper_only_policy_ignores_pose_proprio(arch):
    base = debug_config().policy
    pol = make_policy(PolicyConfig.from_dict({**base.to_dict(), "arch": arch,
                                              "proprio_features": ["gripper_qpos"]})).eval()
    b = _batch()
    noise = torch.randn(3, base.horizon, base.action_dim)
    a1 = pol.sample_actions(b, noise=noise)
    b2 = dict(b)
    p = b["proprio"].clone()
    p[:, :7] += 5.0                       # EEF position and quaternion changed
    p[:, 8:] -= 3.0                       # joints changed
    b2["proprio"] = p
    torch.testing.assert_close(pol.sample_actions(b2, noise=noise), a1)
    b3 = dict(b)
    p = b["proprio"].clone()
    p[:, 7] += 1.0                        # gripper opening changed
    b3["proprio"] = p
    assert not torch.allclose(pol.sample_actions(b3, noise=noise), a1)


def test_coordconv_changes_the_encoder_input_only():
    base = debug_config().policy
    plain = make_policy(base)
    coords = make_policy(PolicyConfig.from_dict({**base.to_dict(), "vision_coords": True}))
    assert coords.num_parameters() - plain.num_parameters() == 2 * base.vision_stem ** 2 * base.vision_channels[0]
    out = coords.observation_tokens(_batch())
    assert out.shape == (3, base.num_prefix_tokens, base.d_model) and torch.isfinite(out).all()


# ----------------------------------------------------------------------------- augmentation
def test_color_jitter_and_camera_dropout():
    imgs = _batch(b=64)["agentview_rgb"]
    assert color_jitter(imgs, 0.0) is imgs and camera_dropout(imgs, 0.0) is imgs
    g1, g2 = torch.Generator().manual_seed(3), torch.Generator().manual_seed(3)
    j1, j2 = color_jitter(imgs, 0.3, g1), color_jitter(imgs, 0.3, g2)
    assert torch.equal(j1, j2) and j1.dtype == torch.uint8 and not torch.equal(j1, imgs)
    flat = torch.full((4, 8, 8, 3), 100, dtype=torch.uint8)   # a flat image only shifts / scales
    out = color_jitter(flat, 0.3, torch.Generator().manual_seed(0)).float()
    assert (out.std(dim=(1, 2)) == 0).all()
    d = camera_dropout(imgs, 0.5, torch.Generator().manual_seed(1))
    blank = (d.flatten(1) == 0).all(1)
    assert 16 < int(blank.sum()) < 48
    assert torch.equal(d[~blank], imgs[~blank])


def test_dart_perturbs_translation_only():
    rng = np.random.default_rng(0)
    a = np.array([0.5, -0.2, 0.9, 0.1, 0.2, 0.3, 1.0])
    assert dart_perturb(a, rng, 0.0) is a
    state = rng.bit_generator.state
    b = dart_perturb(a, rng, 0.5)
    assert rng.bit_generator.state != state
    assert np.all(b[3:] == a[3:]) and not np.allclose(b[:3], a[:3]) and np.all(np.abs(b) <= 1.0)


def test_dart_demos_keep_expert_labels_and_succeed(tmp_path):
    from ectlab.data.demos import generate_demos
    kw = dict(suite="spatial", task="spatial_00", n_demos=1, max_attempts=3, seed=5, layout_noise=0.02,
              waypoint_noise=0.005, image_size=32, control_hz=20, physics_dt=0.002)
    clean = generate_demos(str(tmp_path / "clean.hdf5"), **kw)
    noisy = generate_demos(str(tmp_path / "dart.hdf5"), action_noise=0.3, **kw)
    assert clean["successes"] == noisy["successes"] == 1
    import h5py
    with h5py.File(tmp_path / "clean.hdf5") as fc, h5py.File(tmp_path / "dart.hdf5") as fd:
        gc, gd = fc["data/demo_0"], fd["data/demo_0"]
        assert float(gd.attrs["action_noise"]) == 0.3
        # same scene and plan: the first (clean) expert action is identical ...
        np.testing.assert_allclose(gc["actions"][0], gd["actions"][0], atol=1e-6)
        # ... but the executed path differs, and the labels stay bounded expert commands
        n = min(len(gc["actions"]), len(gd["actions"]))
        assert np.abs(gc["obs/ee_pos"][:n] - gd["obs/ee_pos"][:n]).max() > 1e-3
        assert np.abs(gd["actions"][()]).max() <= 1.0


# ----------------------------------------------------------------------------- held-out split
def test_heldout_split_is_seeded_disjoint_and_excluded_from_every_scale(data):
    d, fs, _ = data
    names = [f"demo_{i}" for i in range(6)]
    tr, ho = heldout_split(names, 2, 0, "task_a.hdf5")
    assert len(ho) == 2 and set(tr) | set(ho) == set(names) and not set(tr) & set(ho)
    assert heldout_split(list(reversed(names)), 2, 0, "task_a.hdf5") == (tr, ho)
    assert heldout_split(names, 2, 1, "task_a.hdf5")[1] != ho or heldout_split(names, 2, 2, "task_a.hdf5")[1] != ho
    with pytest.raises(ValueError, match="cannot hold out"):
        heldout_split(names, 6, 0, "x")
    out = write_subsets(fs, str(d / "subsets.json"), [25, 50, 100], None, 0, heldout_per_task=2)
    for f in fs:
        held = set(out["heldout"][f])
        assert len(held) == 2
        for s in ("25", "50", "100"):
            assert not held & set(out[s][f])
        assert len(out["100"][f]) == 4
    assert json.loads((d / "subsets.json").read_text()) == out


def test_trainconfig_rejects_heldout_leak(data):
    _, fs, _ = data
    with pytest.raises(ValueError, match="also in the training selection"):
        TrainConfig(original_files=fs, original_demos=(("demo_0", "demo_1"), ("demo_0",)),
                    heldout_demos=(("demo_1",), ()))


# ----------------------------------------------------------------------------- validation
class _LookupPolicy:
    """Returns the recorded chunk of the validation example matched by one observation
    key: ``agentview`` (an image-reading policy) or ``wrist`` + ``proprio`` (one that
    ignores the agent view)."""

    def __init__(self, ds, key):
        self.ds, self.key = ds, key
        self.cfg = type("C", (), {"horizon": ds.horizon, "action_dim": 7})()
        self.device = torch.device("cpu")
        self.table = {self._k(ds.agentview[i], ds.wrist[i], ds.proprio[i]): i for i in range(len(ds))}

    def _k(self, av, wr, pr):
        return av.numpy().tobytes() if self.key == "agentview" else wr.numpy().tobytes() + pr.numpy().tobytes()

    def sample_actions(self, batch, noise=None):
        rows = [self.table[self._k(a, w, p)] for a, w, p in
                zip(batch["agentview_rgb"], batch["eye_in_hand_rgb"], batch["proprio"])]
        return self.ds.actions[self.ds.chunk_index[torch.as_tensor(rows)]]

    def loss(self, batch, generator=None):
        return torch.zeros(batch["actions"].shape[0])


def test_branch_accuracy_and_image_reliance_on_known_policies(data):
    d, fs, emb = data
    vs = build_validation_set(fs, [["demo_0", "demo_3"], ["demo_2"]], str(d / "pairs.csv"), emb, horizon=4)
    assert vs.n_originals == 3 and len(vs.families) == 3
    assert all(f.transforms == ["original", "mirror_x"] for f in vs.families)
    img = validate(_LookupPolicy(vs.dataset, "agentview"), vs)
    assert img["branch_acc"] == 1.0 and img["image_follow"] == 1.0 and img["image_follow_t0"] == 1.0
    assert img["chunk_mse"] == 0.0 and img["n_families"] == 3
    blind = validate(_LookupPolicy(vs.dataset, "wrist"), vs)
    assert blind["branch_acc"] == 1.0 and blind["image_follow"] == 0.0


def test_training_writes_validation_rows_and_resume_keeps_them(data, tmp_path):
    d, fs, emb = data
    held = (("demo_0",), ("demo_1",))
    train_names = tuple(tuple(n for n in (f"demo_{i}" for i in range(6)) if n not in h) for h in held)
    cfg = debug_config(mode="ect_data", original_files=tuple(fs), original_demos=train_names, heldout_demos=held,
                       pair_index=str(d / "pairs.csv"), steps=6, validate_every=2, checkpoint_every=2, threads=1)
    out = tmp_path / "run"
    s1 = train(cfg, out, max_steps=4, embeddings=emb)
    rows = json.loads((out / "validation.json").read_text())
    assert [r["step"] for r in rows] == [2, 4]
    s2 = train(cfg, out, embeddings=emb)
    rows = json.loads((out / "validation.json").read_text())
    assert [r["step"] for r in rows] == [2, 4, 6] and s2["validation"]["step"] == 6
    assert s1["n_original_demos"] == 10                 # held-out demos are not trained on
    v = rows[-1]
    for k in ("heldout_loss", "chunk_mse", "branch_acc", "image_follow", "probe_cm"):
        assert v[k] is not None and np.isfinite(v[k])
    # a fresh uninterrupted run gives the same rows (validation does not disturb training RNG)
    train(cfg, tmp_path / "fresh", embeddings=emb)
    fresh = json.loads((tmp_path / "fresh" / "validation.json").read_text())
    assert fresh == rows


def test_validation_table_reads_final_rows_and_names_bad_files(tmp_path):
    from ectlab.training.validation import validation_figure, validation_table
    paths = []
    for method, acc in (("standard", 0.5), ("ect_data", 0.9)):
        p = tmp_path / "models" / "prefix" / method / "s100" / "seed0" / "validation.json"
        p.parent.mkdir(parents=True)
        p.write_text(json.dumps([{"step": 10, "branch_acc": 0.1, "heldout_loss": 2.0},
                                 {"step": 20, "branch_acc": acc, "heldout_loss": 1.0, "image_follow": 0.3,
                                  "branch_acc_by_transform": {"mirror_y": acc}}]))
        paths.append(str(p))
    df = validation_table(paths)
    assert list(df["method"]) == ["standard", "ect_data"] and list(df["step"]) == [20, 20]
    assert list(df["branch_acc"]) == [0.5, 0.9] and list(df["branch_acc_mirror_y"]) == [0.5, 0.9]
    validation_figure(paths, str(tmp_path / "v.png"))
    assert (tmp_path / "v.png").stat().st_size > 1000
    bad = tmp_path / "models" / "prefix" / "ect_loss" / "s100" / "seed0" / "validation.json"
    bad.parent.mkdir(parents=True)
    bad.write_text("[]")
    with pytest.raises(ValueError, match="ect_loss/s100/seed0/validation.json"):
        validation_table(paths + [str(bad)])


def test_standard_models_are_validated_on_counterpart_families(data, tmp_path):
    d, fs, emb = data
    held = (("demo_0",), ("demo_1",))
    train_names = tuple(tuple(n for n in (f"demo_{i}" for i in range(6)) if n not in h) for h in held)
    cfg = debug_config(mode="standard", original_files=tuple(fs), original_demos=train_names, heldout_demos=held,
                       validation_pairs=str(d / "pairs.csv"), steps=2, threads=1)
    s = train(cfg, tmp_path / "std", embeddings=emb)
    assert s["n_counterpart_demos"] == 0                      # trained on originals only ...
    assert s["validation"]["n_families"] == 2                 # ... validated on the held-out families
    assert 0.0 <= s["validation"]["branch_acc"] <= 1.0


def test_recipe_registry_and_study_table():
    from ectlab.config import validate_config
    from ectlab.studies.recipe import DATA_VARIANTS, RECIPES, study_table
    for name, r in RECIPES.items():             # every recipe is a valid config recipe
        pol = {k: list(v) if isinstance(v, tuple) else v for k, v in r["policy"].items()}
        validate_config({"training": {"recipe": {"policy": pol, "train": r["train"]}}})
        assert r["data"] == "default" or r["data"] in DATA_VARIANTS, name
    # the adopted default is the first-step study's winner (docs/first_step_study.md)
    win = RECIPES["fs_aux_early5"]
    assert validate_config({})["training"]["recipe"] == {
        "policy": {k: list(v) if isinstance(v, tuple) else v for k, v in win["policy"].items()},
        "train": win["train"]}
    from ectlab.config import load_config
    assert load_config("config/config.yaml")["training"]["recipe"] == validate_config({})["training"]["recipe"]
    res = [{"recipe": "a", "arch": "prefix", "method": "standard", "seed": 0, "steps": 10, "cpu_minutes_train": 1.0,
            "id": {"spatial": {"n": 10, "successes": 7}, "goal": {"n": 10, "successes": 9}},
            "validation": {"branch_acc": 0.5}},
           {"recipe": "b", "arch": "prefix", "method": "standard", "seed": 0, "steps": 10, "cpu_minutes_train": 1.0,
            "id": {"spatial": {"n": 10, "successes": 10}, "goal": {"n": 10, "successes": 10}}, "validation": None}]
    df = study_table(res)
    assert list(df["recipe"]) == ["b", "a"] and list(df["id_pooled"]) == [1.0, 0.8]
    assert df.loc[1, "id_spatial"] == "7/10" and df.loc[1, "id_ci"] == "[0.58, 0.92]"
