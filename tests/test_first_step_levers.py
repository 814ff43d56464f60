"""The first-step levers (issue: ECT models that choose their branch at the first step) and
the ECT-definition controls: each switch changes what it says and nothing when off."""
from __future__ import annotations

import csv

import numpy as np
import pandas as pd
import pytest
import torch

from ectlab.config import validate_config
from ectlab.policy import PolicyConfig, make_policy
from ectlab.policy import flow
from ectlab.policy.layers import spatial_softmax
from ectlab.training import (IndependentSampler, PairSampler, TrainConfig, build_training_data, debug_config,
                             ect_pair_loss, standard_loss, train)
from ectlab.training.aux_targets import grasp_place, normalized_example_targets
from ectlab.training.samplers import early_weights
from ectlab.training.synthetic import write_mirrored_counterparts, write_synthetic_demos
from ectlab.training.train import clipped_share

torch.set_num_threads(1)
INSTR = ["put the red block on the plate", "open the top drawer"]


@pytest.fixture(scope="module")
def demo_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("levers")
    a = write_synthetic_demos(d / "task_a.hdf5", 3, [10, 12, 7], 32, task="task_a", instruction=INSTR[0], seed=1)
    b = write_synthetic_demos(d / "task_b.hdf5", 2, [9, 11], 32, task="task_b", instruction=INSTR[1], seed=2)
    pa = write_mirrored_counterparts(a, d / "task_a_cp.hdf5", length_delta=4)
    pa2 = write_mirrored_counterparts(a, d / "task_a_cp2.hdf5", length_delta=2)   # task_a: two counterparts each
    pa2["transform"] = "mirror_b"
    pb = write_mirrored_counterparts(b, d / "task_b_cp.hdf5", length_delta=2)
    pd.concat([pa, pa2, pb]).to_csv(d / "pairs.csv", index=False)
    return d


@pytest.fixture(scope="module")
def emb():
    rng = np.random.default_rng(0)
    return {s: (v / np.linalg.norm(v)).astype(np.float32) for s, v in ((s, rng.normal(size=384)) for s in INSTR)}


def cfg_for(d, mode="standard", **kw):
    base = dict(mode=mode, original_files=(str(d / "task_a.hdf5"), str(d / "task_b.hdf5")),
                pair_index=str(d / "pairs.csv"), threads=1)
    base.update(kw)
    return debug_config(**base)


# ----------------------------------------------------------------------------- first-step oversampling
def test_early_weights_and_weighted_independent_sampler():
    assert early_weights(np.arange(5), 0, 5.0) is None and early_weights(np.arange(5), 2, 1.0) is None
    np.testing.assert_array_equal(early_weights(np.arange(5), 2, 5.0), [5, 5, 1, 1, 1])
    t = np.tile(np.arange(10), 100)                         # 100 demos of 10 steps
    s = IndependentSampler(np.arange(t.size), 64, seed=3, weights=early_weights(t, 2, 5.0))
    p = s.probabilities()
    assert p.sum() == pytest.approx(1.0)
    assert p[t < 2].sum() == pytest.approx(10 / 18)          # 2 x 5 against 8 x 1 per demo
    draws = np.concatenate([s.sample() for _ in range(300)])
    assert np.mean(t[draws] < 2) == pytest.approx(10 / 18, abs=0.03)
    # off: the uniform stream is unchanged (existing models stay bit-identical)
    a = IndependentSampler(np.arange(50), 8, seed=3)
    b = IndependentSampler(np.arange(50), 8, seed=3, weights=None)
    rng = np.random.Generator(np.random.PCG64(3))
    for _ in range(3):
        want = rng.integers(0, 50, 8)
        np.testing.assert_array_equal(a.sample(), want)
        np.testing.assert_array_equal(b.sample(), want)
    with pytest.raises(ValueError):
        IndependentSampler(np.arange(5), 2, 0, weights=np.ones(4))


def test_training_data_applies_early_focus(demo_dir, emb):
    data = build_training_data(cfg_for(demo_dir, "ect_data", early_steps=2, early_weight=4.0), embeddings=emb)
    t = data.dataset.example_t.numpy()
    p = data.sampler.probabilities()
    assert p[t == 0][0] == pytest.approx(4 * p[t == 5][0])
    pair = build_training_data(cfg_for(demo_dir, "ect_loss", early_steps=2, early_weight=4.0), embeddings=emb)
    ts = [pair.dataset.example_t[pair.sampler.sample_pairs()[0]].numpy() for _ in range(400)]
    ts = np.concatenate(ts)
    src_len = pair.sampler.src_len
    want = (4 * 2 * len(src_len)) / (4 * 2 * len(src_len) + (src_len - 2).sum())
    assert np.mean(ts < 2) == pytest.approx(want, abs=0.03)


# ----------------------------------------------------------------------------- pair samplers
def _family_shares(sampler):
    p = sampler.pair_probabilities()
    return pd.Series(p).groupby(sampler.src_demo).sum()


def test_paper_and_balanced_pair_samplers(demo_dir, emb):
    """The paper's sampler draws a source with k counterparts k times as often (e ~ E
    uniform); the balanced control gives every family its ECT-data share (1 + k) x length."""
    paper = build_training_data(cfg_for(demo_dir, "ect_loss"), embeddings=emb).sampler
    bal = build_training_data(cfg_for(demo_dir, "ect_loss", pair_sampling="balanced"), embeddings=emb).sampler
    ds = paper.dataset
    k = pd.Series(paper.src_demo).value_counts().sort_index()
    length = pd.Series(ds.demo_length[k.index], index=k.index)
    assert set(k.values) == {1, 2}                               # task_a: 2 counterparts, task_b: 1
    pd.testing.assert_series_equal(_family_shares(paper), k * length / (k * length).sum(), check_names=False)
    pd.testing.assert_series_equal(_family_shares(bal), (1 + k) * length / ((1 + k) * length).sum(),
                                   check_names=False)
    # empirical: the draws follow the stated shares
    draws = np.concatenate([bal.sample_pairs()[0] for _ in range(500)])
    fam = pd.Series(ds.example_demo[draws].numpy()).value_counts(normalize=True).sort_index()
    want = (1 + k) * length / ((1 + k) * length).sum()
    np.testing.assert_allclose(fam.reindex(want.index).values, want.values, atol=0.03)
    # the paper's default keeps its integer stream (existing ECT-loss models unchanged)
    again = PairSampler(str(demo_dir / "pairs.csv"), ds, 8, seed=5)
    rng = np.random.Generator(np.random.PCG64(5))
    u = rng.integers(0, int(again.src_len.sum()), 4)
    p = np.searchsorted(np.cumsum(again.src_len), u, side="right")
    np.testing.assert_array_equal(again.sample_pairs()[0], ds.demo_start[again.src_demo[p]]
                                  + u - (np.cumsum(again.src_len)[p] - again.src_len[p]))


def test_pair_reduction_mean_is_half_the_sum(demo_dir, emb):
    data = build_training_data(cfg_for(demo_dir, "ect_loss"), embeddings=emb)
    torch.manual_seed(0)
    policy = make_policy(debug_config().policy)
    policy.set_norm_stats(data.dataset.norm_stats())
    batch = data.dataset.get_batch(data.sampler.sample())
    s = ect_pair_loss(policy, batch, torch.Generator().manual_seed(1))
    m = ect_pair_loss(policy, batch, torch.Generator().manual_seed(1), reduction="mean")
    torch.testing.assert_close(m.loss, 0.5 * s.loss)
    torch.testing.assert_close(m.loss, m.example_loss)
    with pytest.raises(ValueError):
        ect_pair_loss(policy, batch, reduction="max")


def test_clipped_share(tmp_path):
    p = tmp_path / "log.csv"
    with p.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["step", "loss", "lr", "example_loss", "grad_norm", "aux_loss"])
        for i, g in enumerate([0.5, 1.5, 2.0, 0.9]):
            w.writerow([i + 1, 0.1, 1e-3, 0.1, g, ""])
    assert clipped_share(p, 1.0) == 0.5
    assert clipped_share(p, 0.0) is None


# ----------------------------------------------------------------------------- several draws per observation
def test_flow_draws_share_one_encoding(demo_dir, emb):
    data = build_training_data(cfg_for(demo_dir, "ect_data"), embeddings=emb)
    torch.manual_seed(0)
    policy = make_policy(debug_config().policy)
    policy.set_norm_stats(data.dataset.norm_stats())
    batch = data.dataset.get_batch(data.sampler.sample())
    calls = {"n": 0}
    enc = policy.encode

    def counting(b):
        calls["n"] += 1
        return enc(b)

    policy.encode = counting
    out = standard_loss(policy, batch, torch.Generator().manual_seed(2), draws=3)
    assert calls["n"] == 1                                       # one prefix pass for three draws
    b = batch["lang_emb"].shape[0]
    assert out.noise.shape[0] == 3 * b and out.per_example.shape == (b,)
    # each draw equals a single-draw loss with that draw's noise and time
    singles = torch.stack([policy.loss(batch, noise=out.noise[j * b:(j + 1) * b], t=out.t[j * b:(j + 1) * b])
                           for j in range(3)])
    torch.testing.assert_close(out.per_example, singles.mean(0))
    one = standard_loss(policy, batch, torch.Generator().manual_seed(2))
    ref = policy.loss(batch, noise=one.noise, t=one.t)
    torch.testing.assert_close(one.per_example, ref)             # K = 1 is the plain loss


def test_flow_draws_keep_pairs_sharing_noise(demo_dir, emb):
    data = build_training_data(cfg_for(demo_dir, "ect_loss"), embeddings=emb)
    policy = make_policy(debug_config().policy)
    policy.set_norm_stats(data.dataset.norm_stats())
    batch = data.dataset.get_batch(data.sampler.sample())
    out = ect_pair_loss(policy, batch, torch.Generator().manual_seed(2), draws=2)
    b = batch["lang_emb"].shape[0]
    p = b // 2
    for j in range(2):
        n, t = out.noise[j * b:(j + 1) * b], out.t[j * b:(j + 1) * b]
        assert torch.equal(n[:p], n[p:]) and torch.equal(t[:p], t[p:])
    assert not torch.equal(out.noise[:b], out.noise[b:])         # the draws differ


# ----------------------------------------------------------------------------- flow-time schedule
def test_time_schedule_alpha_moves_mass_to_the_noise_end():
    g = torch.Generator().manual_seed(0)
    for alpha in (1.5, 4.0):
        t = flow.sample_time(200000, alpha, 0.999, g)
        assert float(t.mean()) == pytest.approx(0.999 / (alpha + 1), abs=3e-3)   # E[t] = s / (alpha + 1)
    t15, t4 = flow.sample_time(100000, 1.5, 0.999, g), flow.sample_time(100000, 4.0, 0.999, g)
    assert float((t4 < 0.2).float().mean()) > float((t15 < 0.2).float().mean()) + 0.2


# ----------------------------------------------------------------------------- auxiliary head
def test_grasp_place_targets():
    T = 10
    prop = np.zeros((T, 14))
    prop[:, 0] = np.arange(T)                                    # x = t
    act = -np.ones((T, 7))
    act[3:7, 6] = 1.0                                            # closed from t = 3 to 6
    np.testing.assert_array_equal(grasp_place(prop, act), [3, 0, 0, 7, 0, 0])
    act[3:, 6] = 1.0                                             # never re-opens: release = last
    np.testing.assert_array_equal(grasp_place(prop, act), [3, 0, 0, 9, 0, 0])
    act[:, 6] = -1.0                                             # a push: farthest point, last point
    prop[:, 0] = [0, 1, 2, 5, 4, 3, 2, 1, 1, 1]
    np.testing.assert_array_equal(grasp_place(prop, act), [5, 0, 0, 1, 0, 0])


def test_aux_head_reads_the_action_context_and_trains(demo_dir, emb, tmp_path):
    with pytest.raises(ValueError):
        cfg_for(demo_dir, aux_weight=1.0)                        # a weight needs a head
    for arch in ("prefix", "cross"):
        cfg = cfg_for(demo_dir, "ect_data", policy={"aux_head": "grasp_place", "arch": arch}, aux_weight=1.0,
                      steps=40, lr=3e-3)
        data = build_training_data(cfg, embeddings=emb)
        y = normalized_example_targets(data.dataset, "grasp_place")
        assert y.shape == (len(data.dataset), 6)
        np.testing.assert_allclose(y.numpy()[data.dataset.demo_start].mean(0), 0, atol=1e-5)
        policy = make_policy(cfg.policy)
        batch = data.dataset.get_batch(np.arange(6))
        assert policy.aux_predict(policy.encode(batch)).shape == (6, 6)
        summary = train(cfg, tmp_path / arch, embeddings=emb)
        with open(tmp_path / arch / "log.csv") as f:
            aux = [float(r["aux_loss"]) for r in csv.DictReader(f)]
        assert len(aux) == 40 and np.mean(aux[-10:]) < np.mean(aux[:10])    # the head learns
        assert summary["clipped_share"] is not None
    plain = make_policy(debug_config().policy)
    assert plain.aux is None
    with pytest.raises(ValueError):
        plain.aux_predict(None)


# ----------------------------------------------------------------------------- keypoints
def test_spatial_softmax_finds_the_peak():
    x = torch.full((1, 2, 5, 7), -30.0)
    x[0, 0, 4, 6] = 30.0                                         # bottom-right
    x[0, 1, 0, 0] = 30.0                                         # top-left
    kp = spatial_softmax(x)
    torch.testing.assert_close(kp, torch.tensor([[[1.0, 1.0], [-1.0, -1.0]]]), atol=1e-4, rtol=0)


def test_keypoint_tokens_are_added_per_camera():
    base = debug_config().policy
    kp = PolicyConfig.from_dict({**base.to_dict(), "vision_keypoints": True})
    assert kp.num_prefix_tokens == base.num_prefix_tokens + 2
    p = make_policy(kp)
    b = 3
    batch = {"agentview_rgb": torch.randint(0, 255, (b, 32, 32, 3), dtype=torch.uint8),
             "eye_in_hand_rgb": torch.randint(0, 255, (b, 32, 32, 3), dtype=torch.uint8),
             "proprio": torch.randn(b, 14), "lang_emb": torch.randn(b, 384)}
    assert p.observation_tokens(batch).shape == (b, kp.num_prefix_tokens, kp.d_model)
    assert p.sample_actions(batch).shape == (b, kp.horizon, kp.action_dim)


# ----------------------------------------------------------------------------- guidance on the agent view
def test_guidance_mixes_conditional_and_agent_blank_velocities():
    base = debug_config().policy
    torch.manual_seed(0)
    p1 = make_policy(base).eval()
    b = 4
    batch = {"agentview_rgb": torch.randint(0, 255, (b, 32, 32, 3), dtype=torch.uint8),
             "eye_in_hand_rgb": torch.randint(0, 255, (b, 32, 32, 3), dtype=torch.uint8),
             "proprio": torch.randn(b, 14), "lang_emb": torch.randn(b, 384)}
    noise = torch.randn(b, base.horizon, base.action_dim)
    blank = dict(batch, agentview_rgb=torch.zeros_like(batch["agentview_rgb"]))

    def with_w(w):
        p = make_policy(PolicyConfig.from_dict({**base.to_dict(), "guidance_weight": w})).eval()
        p.load_state_dict(p1.state_dict())
        return p

    cond = p1.sample_actions(batch, noise=noise, normalized=True)
    torch.testing.assert_close(with_w(1.0).sample_actions(batch, noise=noise, normalized=True), cond)
    torch.testing.assert_close(with_w(0.0).sample_actions(batch, noise=noise, normalized=True),
                               p1.sample_actions(blank, noise=noise, normalized=True))
    # w = 2, one Euler step: a1 = a0 + v_u + 2 (v_c - v_u) exactly
    p2 = with_w(2.0)
    a0 = noise
    t0 = torch.zeros(b)
    vc, vu = p1.velocity(p1.encode(batch), a0, t0), p1.velocity(p1.encode(blank), a0, t0)
    torch.testing.assert_close(p2.sample_actions(batch, noise=noise, normalized=True, num_steps=1),
                               a0 + vu + 2.0 * (vc - vu))


def test_agent_dropout_blanks_only_the_agent_view(demo_dir, emb):
    data = build_training_data(cfg_for(demo_dir), embeddings=emb)
    rows = np.arange(len(data.dataset))
    out = data.dataset.get_batch(rows, torch.Generator().manual_seed(0), agent_dropout=0.5)
    blank = (out["agentview_rgb"].flatten(1).amax(1) == 0)
    assert 0.3 < float(blank.float().mean()) < 0.7
    assert (out["eye_in_hand_rgb"].flatten(1).amax(1) > 0).all()


# ----------------------------------------------------------------------------- config
def test_lever_switches_validate():
    with pytest.raises(ValueError):
        TrainConfig(pair_sampling="uniform")
    with pytest.raises(ValueError):
        TrainConfig(flow_draws=0)
    with pytest.raises(ValueError):
        TrainConfig(early_weight=0.0)
    with pytest.raises(ValueError):
        PolicyConfig(aux_head="target_xy")
    import yaml
    cfg = yaml.safe_load(open("config/config.yaml"))
    cfg["training"]["recipe"] = {"policy": {"aux_head": "grasp_place", "time_beta_alpha": 3.0,
                                            "vision_keypoints": True, "guidance_weight": 2.0},
                                 "train": {"aux_weight": 0.1, "early_steps": 16, "early_weight": 5.0,
                                           "flow_draws": 4, "agent_dropout": 0.1, "pair_sampling": "balanced",
                                           "pair_reduction": "mean"}}
    validate_config(cfg)
    cfg["training"]["recipe"]["train"]["pair_sampling"] = "uniform"
    with pytest.raises(Exception, match="pair_sampling"):
        validate_config(cfg)


# ----------------------------------------------------------------------------- separability of constructions
def test_separability_tells_a_visible_mirror_from_an_invisible_one():
    from ectlab.data.separability import frame_features, separability_rows
    rng = np.random.default_rng(0)
    frames, rows = {}, []
    for i in range(10):
        img = rng.integers(0, 30, (32, 32, 3), dtype=np.uint8)
        x, y = rng.integers(4, 10, 2)
        img[y:y + 4, x:x + 4] = 255                                # an object on the left half
        frames[("o", f"d{i}")] = img
        frames[("m", f"d{i}")] = img[:, ::-1].copy()               # visible: mirrored left-right
        frames[("s", f"d{i}")] = img.copy()                        # invisible: the same frame
        for tr, f in (("mirror_y", "m"), ("same", "s")):
            rows.append({"suite": "spatial", "task": "t", "source_file": "o", "source_demo": f"d{i}",
                         "counterpart_file": f, "counterpart_demo": f"d{i}", "transform": tr})
    out = separability_rows(pd.DataFrame(rows), read=lambda f, d: frames[(f, d)]).set_index("branch")
    assert out.loc["mirror_y", "recall"] == 1.0 and out.loc["mirror_y", "between_within"] > 1.0
    assert out.loc["same", "between_within"] == 0.0
    assert out.loc["same", "recall"] + out.loc["original", "recall"] <= 1.0 + 1e-9   # cannot tell them apart
    assert frame_features(np.zeros((2, 40, 40, 3), np.uint8)).shape == (2, 16 * 16 * 3)


def test_pair_transforms_keep_only_the_named_constructions(demo_dir, emb):
    full = build_training_data(cfg_for(demo_dir, "ect_data"), embeddings=emb)
    only = build_training_data(cfg_for(demo_dir, "ect_data", pair_transforms=["mirror_b"]), embeddings=emb)
    pairs = build_training_data(cfg_for(demo_dir, "ect_loss", pair_transforms=["mirror_b"]), embeddings=emb)
    assert only.n_counterpart_demos == 3 < full.n_counterpart_demos == 8   # task_a's second mirror only
    assert pairs.sampler.num_pairs == 3
    assert all("cp2" in only.dataset.demos[i].file for i in range(only.dataset.num_demos)
               if "_cp" in only.dataset.demos[i].file)


def test_recipe_studies_never_score_swap_or_task():
    from ectlab.studies.recipe import eval_id
    for cell in ("swap", "task"):
        with pytest.raises(ValueError, match="never"):
            eval_id("unused.pt", {}, cell=cell)


def test_construction_diagnostic_recipes_train_one_construction_and_score_nuisance_cells():
    """The Spatial per-construction diagnostic (paper tab. object_transform_diagnostics): each
    recipe is the adopted recipe with one construction's counterparts, scored on ID, Sem, Obj."""
    from ectlab.studies.recipe import RECIPES, STUDY_CELLS
    base = RECIPES["fs_aux_early5"]
    for t in ("mirror_x", "mirror_y", "mirror_xy"):
        rec = RECIPES[f"fs_aux_early5_only_{t}"]
        assert rec["train"] == {**base["train"], "pair_transforms": [t]} and rec["policy"] == base["policy"]
        assert set(rec["eval_cells"]) == {"sem", "obj"} <= set(STUDY_CELLS)
    allm = RECIPES["fs_aux_early5_all_mirrors"]
    assert "pair_transforms" not in allm["train"] and allm["train"] == base["train"]


def test_study_table_shows_the_nuisance_cells_of_a_run():
    from ectlab.studies.recipe import study_table
    res = {"recipe": "r", "arch": "prefix", "method": "ect_loss", "seed": 0, "steps": 10, "cpu_minutes_train": 1.0,
           "id": {"spatial": {"n": 20, "successes": 15}},
           "cells": {"sem": {"spatial": {"n": 12, "successes": 9}}, "obj": {"spatial": {"n": 12, "successes": 4}}}}
    row = study_table([res]).iloc[0]
    assert (row["id_spatial"], row["sem_spatial"], row["obj_spatial"]) == ("15/20", "9/12", "4/12")
    assert row["id_pooled"] == 0.75
