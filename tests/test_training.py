"""Training: dataset, augmentation, samplers, ECT pair loss, nested subsets, the training
loop (loss decreases, bit-exact resume, checkpoint round-trip, seeding)."""
from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
import torch

from ectlab.policy import make_policy
from ectlab.training import (DemoDataset, IndependentSampler, PairSampler, TrainConfig, aligned_timestep,
                             build_training_data, debug_config, ect_pair_loss, load_checkpoint, load_policy,
                             lr_factor, nested_subsets, random_shift, standard_loss, train)
from ectlab.training.synthetic import write_mirrored_counterparts, write_synthetic_demos

torch.set_num_threads(1)

INSTR = ["put the red block on the plate", "open the top drawer"]


@pytest.fixture(scope="module")
def demo_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("demos")
    a = write_synthetic_demos(d / "task_a.hdf5", 3, [10, 12, 7], 32, task="task_a", instruction=INSTR[0], seed=1)
    b = write_synthetic_demos(d / "task_b.hdf5", 2, [9, 11], 32, task="task_b", instruction=INSTR[1], seed=2)
    pa = write_mirrored_counterparts(a, d / "task_a_cp.hdf5", length_delta=4)
    pb = write_mirrored_counterparts(b, d / "task_b_cp.hdf5", length_delta=2)
    pd.concat([pa, pb]).to_csv(d / "pairs.csv", index=False)
    return d


@pytest.fixture(scope="module")
def emb():
    rng = np.random.default_rng(0)
    return {s: (v / np.linalg.norm(v)).astype(np.float32) for s, v in
            ((s, rng.normal(size=384)) for s in INSTR)}


def files(d, cp=False):
    names = ["task_a", "task_b"]
    return tuple(str(d / f"{n}{'_cp' if cp else ''}.hdf5") for n in names)


def cfg_for(d, mode="standard", **kw):
    base = dict(mode=mode, original_files=files(d), pair_index=str(d / "pairs.csv"), threads=1)
    base.update(kw)
    return debug_config(**base)


# ----------------------------------------------------------------------------- dataset
def test_dataset_chunks_padding_and_language(demo_dir, emb):
    ds = DemoDataset(files(demo_dir), horizon=4, embeddings=emb)
    assert len(ds) == 10 + 12 + 7 + 9 + 11 and ds.num_demos == 5
    assert ds.agentview.dtype == torch.uint8 and ds.agentview.shape[1:] == (32, 32, 3)
    d = ds.demo_index(files(demo_dir)[0], "demo_2")                # T = 7
    last = ds.example_index(d, 6)
    b = ds.get_batch(np.array([last - 1, last]))
    a = ds.actions
    assert torch.equal(b["actions"][1], a[last].expand(4, -1))     # padded by repeating the last action
    assert torch.equal(b["actions"][0, 0], a[last - 1]) and torch.equal(b["actions"][0, 1:], a[last].expand(3, -1))
    assert b["action_mask"].tolist() == [[True, True, False, False], [True, False, False, False]]
    assert b["proprio"].shape == (2, 14) and b["lang_emb"].shape == (2, 384)
    np.testing.assert_array_equal(b["lang_emb"][0].numpy(), emb[INSTR[0]])
    e = ds.demo_index(files(demo_dir)[1], "demo_0")
    np.testing.assert_array_equal(ds.get_batch([ds.example_index(e, 3)])["lang_emb"][0].numpy(), emb[INSTR[1]])
    with pytest.raises(KeyError):
        DemoDataset(files(demo_dir), horizon=4, embeddings={INSTR[0]: emb[INSTR[0]]})


def test_dataset_demo_selection_and_merge(demo_dir, emb):
    fa, fb = files(demo_dir)
    ds = DemoDataset([fa, fb, fa], [["demo_2"], None, ["demo_0"]], horizon=4, embeddings=emb)
    assert [(d.task, d.name) for d in ds.demos] == [("task_a", "demo_0"), ("task_a", "demo_2"),
                                                    ("task_b", "demo_0"), ("task_b", "demo_1")]
    assert not ds.has_demo(fa, "demo_1")
    with pytest.raises(KeyError):
        DemoDataset([fa], [["demo_9"]], embeddings=emb)


def test_random_shift_matches_pad_crop_and_is_per_example():
    x = torch.randint(0, 256, (16, 12, 10, 3), dtype=torch.uint8)
    y = random_shift(x, 4, torch.Generator().manual_seed(3))
    off = torch.randint(0, 9, (16, 2), generator=torch.Generator().manual_seed(3))
    xp = torch.nn.functional.pad(x.permute(0, 3, 1, 2).float(), (4, 4, 4, 4), mode="replicate").permute(0, 2, 3, 1)
    ref = torch.stack([xp[i, dy:dy + 12, dx:dx + 10] for i, (dy, dx) in enumerate(off.tolist())]).to(torch.uint8)
    assert torch.equal(y, ref)
    same = torch.randint(0, 256, (1, 12, 10, 3), dtype=torch.uint8).expand(16, -1, -1, -1).contiguous()
    out = random_shift(same, 4, torch.Generator().manual_seed(0))
    assert len({out[i].numpy().tobytes() for i in range(16)}) > 8


def test_random_shift_matches_b70cc45():
    from ectlab.training import reference
    cases = [((16, 12, 10, 3), 4), ((7, 64, 64, 3), 4), ((3, 6, 5, 3), 8), ((0, 8, 8, 3), 2), ((4, 9, 9, 1), 1)]
    for shape, pad in cases:
        x = torch.randint(0, 256, shape, dtype=torch.uint8)
        g1, g2 = torch.Generator().manual_seed(5), torch.Generator().manual_seed(5)
        for _ in range(3):
            assert torch.equal(random_shift(x, pad, g1), reference.random_shift(x, pad, g2))
        assert torch.equal(g1.get_state(), g2.get_state())


# ----------------------------------------------------------------------------- samplers
def test_independent_sampler_pools(demo_dir, emb):
    std = build_training_data(cfg_for(demo_dir, "standard"), embeddings=emb)
    assert {d.file for d in std.dataset.demos} == set(files(demo_dir))
    assert std.n_original_demos == 5 and std.n_counterpart_demos == 0
    ectd = build_training_data(cfg_for(demo_dir, "ect_data"), embeddings=emb)
    ds = ectd.dataset
    assert ectd.n_original_demos == 5 and ectd.n_counterpart_demos == 5
    rows = np.concatenate([ectd.sampler.sample() for _ in range(200)])
    cp_files = set(files(demo_dir, cp=True))
    from_cp = np.array([ds.demos[int(ds.example_demo[r])].file in cp_files for r in rows])
    assert 0.3 < from_cp.mean() < 0.7                            # both halves of the pool are drawn
    assert rows.min() >= 0 and rows.max() < len(ds)
    # a subset of originals restricts the counterparts too
    sub = build_training_data(cfg_for(demo_dir, "ect_data", original_demos=(("demo_0",), ("demo_1",))),
                              embeddings=emb)
    assert sorted((d.task, d.name) for d in sub.dataset.demos) == [
        ("task_a", "demo_0"), ("task_a", "demo_0"), ("task_b", "demo_1"), ("task_b", "demo_1")]
    s1 = IndependentSampler(np.arange(5, 9), 32, seed=4)
    draws = s1.sample()
    assert set(draws.tolist()) <= {5, 6, 7, 8}
    s2 = IndependentSampler(np.arange(5, 9), 32, seed=4)
    assert np.array_equal(draws, s2.sample())
    s2.load_state_dict(s1.state_dict())
    assert np.array_equal(s1.sample(), s2.sample())


def test_pair_sampler_matched_pairs(demo_dir, emb):
    data = build_training_data(cfg_for(demo_dir, "ect_loss", batch_size=16), embeddings=emb)
    ds, ps = data.dataset, data.sampler
    assert isinstance(ps, PairSampler) and ps.num_pairs == 5
    index = pd.read_csv(demo_dir / "pairs.csv")
    pairs = {(r.source_file, r.source_demo): (r.counterpart_file, r.counterpart_demo) for r in index.itertuples()}
    for _ in range(20):
        rows = ps.sample()
        assert rows.shape == (16,)
        for s, c in zip(rows[:8], rows[8:]):
            ds_, dc = ds.demos[int(ds.example_demo[s])], ds.demos[int(ds.example_demo[c])]
            assert ds_.instruction == dc.instruction
            assert pairs[(ds_.file, ds_.name)] == (dc.file, dc.name)
            ts, tc = int(ds.example_t[s]), int(ds.example_t[c])
            assert tc == int(np.floor(ts / (ds_.length - 1) * (dc.length - 1) + 0.5))
        batch = ds.get_batch(rows)
        assert torch.equal(batch["lang_emb"][:8], batch["lang_emb"][8:])
    assert aligned_timestep(np.array([0, 9]), np.array([10, 10]), np.array([14, 14])).tolist() == [0, 13]
    assert aligned_timestep(np.array([0]), np.array([1]), np.array([5])).tolist() == [0]


def test_pair_sampler_accepts_natural_pairs_and_checks_instruction(demo_dir, emb):
    fa, fb = files(demo_dir)
    ds = DemoDataset([fa, fb], horizon=4, embeddings=emb)
    natural = pd.DataFrame([{"source_file": fa, "source_demo": "demo_0", "counterpart_file": fa,
                             "counterpart_demo": "demo_1"},
                            {"source_file": fa, "source_demo": "demo_1", "counterpart_file": fa,
                             "counterpart_demo": "demo_2"}])
    ps = PairSampler(natural, ds, 8, seed=0)
    rows = ps.sample()
    src_demo = {ds.demos[int(ds.example_demo[r])].name for r in rows[:4]}
    assert src_demo <= {"demo_0", "demo_1"}
    bad = pd.DataFrame([{"source_file": fa, "source_demo": "demo_0", "counterpart_file": fb,
                         "counterpart_demo": "demo_0"}])
    with pytest.raises(ValueError, match="different instructions"):
        PairSampler(bad, ds, 8, seed=0)
    with pytest.raises(ValueError):
        PairSampler(natural, ds, 7, seed=0)


# ----------------------------------------------------------------------------- losses
def test_ect_loss_shares_noise_and_time(demo_dir, emb):
    cfg = cfg_for(demo_dir, "ect_loss", batch_size=8)
    data = build_training_data(cfg, embeddings=emb)
    torch.manual_seed(0)
    policy = make_policy(cfg.policy)
    policy.set_norm_stats(data.dataset.norm_stats())
    batch = data.dataset.get_batch(data.sampler.sample(), torch.Generator().manual_seed(0), 2)
    seen = {}
    orig = policy.loss_terms

    def spy(batch, noise=None, t=None, generator=None, **kw):
        seen["noise"], seen["t"] = noise, t
        return orig(batch, noise=noise, t=t, generator=generator, **kw)

    policy.loss_terms = spy
    out = ect_pair_loss(policy, batch, torch.Generator().manual_seed(1))
    n, t = seen["noise"], seen["t"]
    assert n.shape == (8, cfg.policy.horizon, 7) and t.shape == (8,)
    assert torch.equal(n[:4], n[4:]) and torch.equal(t[:4], t[4:])
    assert not torch.equal(n[0], n[1])                           # different pairs, different noise
    assert torch.equal(out.noise, n) and torch.equal(out.t, t)
    torch.testing.assert_close(out.loss, (out.per_example[:4] + out.per_example[4:]).mean())
    torch.testing.assert_close(out.loss, 2 * out.example_loss)
    # the two halves carry independently augmented images
    assert not torch.equal(batch["agentview_rgb"][:4], batch["agentview_rgb"][4:])
    std = standard_loss(policy, batch, torch.Generator().manual_seed(1))
    assert not torch.equal(std.noise[:4], std.noise[4:])
    torch.testing.assert_close(std.loss, std.per_example.mean())


# ----------------------------------------------------------------------------- subsets
def test_nested_subsets():
    names = {"task_a": [f"demo_{i}" for i in range(20)], "task_b": [f"demo_{i}" for i in range(7)]}
    s = nested_subsets(names, (0.25, 0.5, 1.0), seed=3)
    assert set(s) == {0.25, 0.5, 1.0}
    for task, all_names in names.items():
        a, b, c = (set(s[f][task]) for f in (0.25, 0.5, 1.0))
        assert a <= b <= c == set(all_names)
    assert [len(s[f]["task_a"]) for f in (0.25, 0.5, 1.0)] == [5, 10, 20]
    assert [len(s[f]["task_b"]) for f in (0.25, 0.5, 1.0)] == [2, 4, 7]
    rev = {k: list(reversed(v)) for k, v in reversed(list(names.items()))}
    assert nested_subsets(rev, (0.25, 0.5, 1.0), seed=3) == s            # deterministic, order-free
    only_a = nested_subsets({"task_a": names["task_a"]}, (0.25, 0.5, 1.0), seed=3)
    assert only_a[0.25]["task_a"] == s[0.25]["task_a"]                  # per-task streams
    assert nested_subsets(names, (0.25, 0.5, 1.0), seed=4)[0.25] != s[0.25]


# ----------------------------------------------------------------------------- training loop
def test_lr_schedule():
    f = [lr_factor(s, 4, 20, 0.1) for s in range(20)]
    assert f[:4] == [0.25, 0.5, 0.75, 1.0]
    assert abs(f[-1] - 0.1) < 1e-12 and all(a >= b for a, b in zip(f[3:], f[4:]))


def _assert_same_state(a, b):
    if isinstance(a, torch.Tensor):
        assert torch.equal(a, b)
    elif isinstance(a, dict):
        assert a.keys() == b.keys()
        for k in a:
            _assert_same_state(a[k], b[k])
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b)
        for x, y in zip(a, b):
            _assert_same_state(x, y)
    else:
        assert a == b


@pytest.mark.parametrize("mode,arch", [("ect_loss", "prefix"), ("ect_data", "cross")])
def test_resume_is_bit_exact(demo_dir, emb, tmp_path, mode, arch):
    cfg = cfg_for(demo_dir, mode, steps=4, policy={"arch": arch})
    train(cfg, tmp_path / "straight", embeddings=emb)
    r1 = train(cfg, tmp_path / "resumed", embeddings=emb, max_steps=2)
    assert r1["end_step"] == 2 and load_checkpoint(tmp_path / "resumed" / "policy.pt")["step"] == 2
    r2 = train(cfg, tmp_path / "resumed", embeddings=emb)
    assert r2["start_step"] == 2 and r2["end_step"] == 4
    a = load_checkpoint(tmp_path / "straight" / "policy.pt")
    b = load_checkpoint(tmp_path / "resumed" / "policy.pt")
    for key in ("model", "ema", "optimizer", "scheduler", "step", "rng", "norm_stats", "config"):
        _assert_same_state(a[key], b[key])
    la = pd.read_csv(tmp_path / "straight" / "log.csv")
    lb = pd.read_csv(tmp_path / "resumed" / "log.csv")
    assert la["step"].tolist() == [1, 2, 3, 4]
    pd.testing.assert_frame_equal(la, lb)
    # finished run: calling again does nothing
    assert train(cfg, tmp_path / "resumed", embeddings=emb)["start_step"] == 4


# ----------------------------------------------------------------------------- fast path == b70cc45
def _assert_same_bits(a, b):
    """Like _assert_same_state, but tensors must agree in dtype, shape and every byte (-0.0 != 0.0)."""
    if isinstance(a, torch.Tensor):
        assert a.dtype == b.dtype and a.shape == b.shape
        assert torch.equal(a.reshape(-1).view(torch.uint8), b.reshape(-1).view(torch.uint8))
    elif isinstance(a, dict):
        assert a.keys() == b.keys()
        for k in a:
            _assert_same_bits(a[k], b[k])
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b)
        for x, y in zip(a, b):
            _assert_same_bits(x, y)
    else:
        assert a == b


def _reference_train(cfg, emb, n):
    """``n`` updates of ``cfg`` the way train() ran them at b70cc45 (ectlab.training.reference)."""
    import random

    from ectlab.seeding import derive_seed
    from ectlab.training import reference
    from ectlab.training.train import EMA, make_loss_fn, make_optimizer, make_scheduler
    random.seed(cfg.seed)
    np.random.seed(derive_seed(cfg.seed, "numpy") & 0xFFFFFFFF)
    torch.manual_seed(cfg.seed)
    data = build_training_data(cfg, embeddings=emb)
    policy = make_policy(cfg.policy)
    policy.set_norm_stats(data.dataset.norm_stats())
    policy.train()
    opt, ema = make_optimizer(policy, cfg), EMA(policy, cfg.ema_decay)
    sched = make_scheduler(opt, cfg)
    gen = torch.Generator().manual_seed(derive_seed(cfg.seed, "noise_time_augment"))
    loss_fn = make_loss_fn(cfg)
    logs = []
    for step in range(n):
        batch = reference.get_batch(data.dataset, data.sampler.sample(), gen, cfg.shift_pad, cfg.color_jitter,
                                    cfg.wrist_dropout, cfg.agent_dropout)
        logs.append(reference.train_step(policy, opt, sched, ema, batch, loss_fn, gen, cfg.grad_clip, step))
    return {"model": policy.state_dict(), "ema": ema.state_dict(), "optimizer": opt.state_dict(),
            "scheduler": sched.state_dict()}, logs


def _assert_matches_reference(cfg, emb, out, n):
    train(cfg, out, embeddings=emb, max_steps=n)
    ck = load_checkpoint(out / "policy.pt")
    ref, logs = _reference_train(cfg, emb, n)
    for key in ("model", "ema", "optimizer", "scheduler"):
        _assert_same_bits(ck[key], ref[key])
    log = pd.read_csv(out / "log.csv")
    for col in ("loss", "lr", "example_loss", "grad_norm"):
        assert log[col].tolist() == [r[col] for r in logs]
    # the checkpoint stores every optimiser / EMA tensor on its own, not views of the flat buffers
    for t in [v for s in ck["optimizer"]["state"].values() for v in s.values()] + list(ck["ema"].values()):
        assert t.untyped_storage().nbytes() == t.numel() * t.element_size()


def test_fast_update_is_bit_identical_to_b70cc45(tmp_path, emb):
    """The main grid's model and recipe (default policy, proprio = gripper_qpos, wrist dropout
    0.5, batch 32, 64 px, horizon 16, the config's lr / warm-up): 50 updates of train() give
    b70cc45's weights, EMA weights, optimiser state and log, bit for bit."""
    from ectlab.policy import PolicyConfig
    d = tmp_path / "demos"
    d.mkdir()
    fa = write_synthetic_demos(d / "a.hdf5", 3, [40, 50, 30], 64, task="a", instruction=INSTR[0], seed=1)
    fb = write_synthetic_demos(d / "b.hdf5", 2, [45, 35], 64, task="b", instruction=INSTR[1], seed=2)
    cfg = TrainConfig(policy=PolicyConfig(proprio_features=("gripper_qpos",)), original_files=(str(fa), str(fb)),
                      steps=5000, batch_size=32, lr=1e-3, warmup_steps=300, wrist_dropout=0.5, threads=1,
                      checkpoint_every=0)
    assert cfg.policy.image_size == 64 and cfg.policy.horizon == 16
    _assert_matches_reference(cfg, emb, tmp_path / "run", 50)


@pytest.mark.parametrize("mode,arch,aux,clip", [("ect_loss", "prefix", "none", 1.0),
                                                ("ect_data", "cross", "none", 0.05),
                                                ("standard", "prefix", "none", 0.0),
                                                ("standard", "prefix", "grasp_place", 1.0)])
def test_fast_update_matches_b70cc45_small(demo_dir, emb, tmp_path, mode, arch, aux, clip):
    """Paired loss, the cross family, no clipping, and a model whose auxiliary head gets no
    gradient (aux_weight 0: the per-tensor fallback path) agree with b70cc45 bit for bit."""
    cfg = cfg_for(demo_dir, mode, steps=12, policy={"arch": arch, "aux_head": aux}, wrist_dropout=0.3,
                  color_jitter=0.1, grad_clip=clip)
    _assert_matches_reference(cfg, emb, tmp_path / "run", 8)


def test_flat_update_eligibility_and_rebuild(demo_dir, emb):
    from ectlab.training.flat_update import FlatUpdate
    from ectlab.training.train import EMA, make_optimizer
    cfg = cfg_for(demo_dir)
    ds = DemoDataset(files(demo_dir), horizon=cfg.policy.horizon, embeddings=emb)
    policy = make_policy(cfg.policy)
    policy.set_norm_stats(ds.norm_stats())
    opt, ema = make_optimizer(policy, cfg), EMA(policy, cfg.ema_decay)
    gen = torch.Generator().manual_seed(0)
    standard_loss(policy, ds.get_batch(np.arange(8), gen, 2), gen).loss.backward()
    eng = FlatUpdate.build(policy, opt, ema)
    assert eng is not None and eng.matches(policy, opt, ema)
    eng.step(1.0, 0)
    state = opt.state_dict()
    assert all(torch.equal(s["step"], torch.tensor(1.0)) for s in state["state"].values())
    opt.load_state_dict(state)                         # replaces the state tensors: the engine must rebuild
    assert not eng.matches(policy, opt, ema)
    assert FlatUpdate.build(policy, opt, ema) is not None
    next(policy.parameters()).grad = None              # a parameter without gradient: per-tensor path
    assert FlatUpdate.build(policy, opt, ema) is None


def test_resume_starts_fresh_on_changed_config(demo_dir, emb, tmp_path):
    train(cfg_for(demo_dir, steps=2), tmp_path / "run", embeddings=emb, max_steps=1)
    r = train(cfg_for(demo_dir, steps=3), tmp_path / "run", embeddings=emb)
    assert r["start_step"] == 0 and r["end_step"] == 3 and "config differs in steps" in r["fresh_reason"]
    straight = train(cfg_for(demo_dir, steps=3), tmp_path / "straight", embeddings=emb)
    _assert_same_state(load_checkpoint(tmp_path / "run" / "policy.pt")["model"],
                       load_checkpoint(tmp_path / "straight" / "policy.pt")["model"])
    assert straight["fresh_reason"] is None


def test_resume_starts_fresh_on_changed_input_content(demo_dir, emb, tmp_path):
    """Same paths, same config, different file content (the stale-resume bug): start fresh."""
    import shutil

    import h5py
    d = tmp_path / "demos"
    shutil.copytree(demo_dir, d)
    cfg = cfg_for(d, steps=4)
    assert train(cfg, tmp_path / "run", embeddings=emb, max_steps=2)["end_step"] == 2
    with h5py.File(files(d)[0], "a") as f:
        f["data/demo_0/actions"][0, 0] += 0.5
    r = train(cfg, tmp_path / "run", embeddings=emb)
    assert r["start_step"] == 0 and r["fresh_reason"] == f"input files changed: {files(d)[0]}"
    # unchanged inputs resume; a finished checkpoint is kept unless the caller says otherwise
    assert train(cfg, tmp_path / "run", embeddings=emb)["start_step"] == 4
    r = train(cfg, tmp_path / "run", embeddings=emb, resume_finished=False)
    assert r["start_step"] == 0 and "finished" in r["fresh_reason"]


def test_a_truncated_checkpoint_is_named_and_resume_starts_fresh(demo_dir, emb, tmp_path, capsys):
    from ectlab.training.checkpoint import CheckpointError, load_policy
    cfg = cfg_for(demo_dir, steps=3)
    train(cfg, tmp_path / "run", embeddings=emb, max_steps=2)
    ck = tmp_path / "run" / "policy.pt"
    data = ck.read_bytes()
    ck.write_bytes(data[: len(data) // 2])                  # a torn copy, as a full disk leaves it
    with pytest.raises(CheckpointError, match=rf"checkpoint {ck} is unreadable \(truncated or corrupt\?\)"):
        load_policy(ck)
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="junk.pt is unreadable"):
        load_checkpoint(tmp_path / "junk.pt")
    torch.save({"weights": torch.zeros(2)}, tmp_path / "other.pt")
    with pytest.raises(CheckpointError, match="other.pt is not an ectlab policy checkpoint"):
        load_checkpoint(tmp_path / "other.pt")
    with pytest.raises(FileNotFoundError, match="missing.pt does not exist"):
        load_checkpoint(tmp_path / "missing.pt")
    r = train(cfg, tmp_path / "run", embeddings=emb)       # the resume point is derivable: train again
    assert r["start_step"] == 0 and r["end_step"] == 3 and r["fresh_reason"].startswith("unreadable: checkpoint")
    assert "not resumed (unreadable: checkpoint" in capsys.readouterr().out
    straight = train(cfg, tmp_path / "straight", embeddings=emb)
    _assert_same_state(load_checkpoint(ck)["model"], load_checkpoint(tmp_path / "straight" / "policy.pt")["model"])


def test_checkpoint_roundtrip_and_outputs(demo_dir, emb, tmp_path):
    cfg = cfg_for(demo_dir, "standard", steps=3)
    train(cfg, tmp_path / "run", embeddings=emb)
    out = tmp_path / "run"
    assert {p.name for p in out.iterdir()} >= {"policy.pt", "log.csv", "config.json", "versions.json"}
    assert TrainConfig.from_dict(json.loads((out / "config.json").read_text())) == cfg
    versions = json.loads((out / "versions.json").read_text())
    assert versions["packages"]["torch"] and versions["device"] == "cpu"
    ck = load_checkpoint(out / "policy.pt")
    assert set(ck) >= {"model", "ema", "optimizer", "scheduler", "step", "rng", "norm_stats", "config"}
    assert ck["step"] == 3
    raw = load_policy(out / "policy.pt", use_ema=False)
    _assert_same_state(raw.state_dict(), ck["model"])
    ema = load_policy(out / "policy.pt")
    _assert_same_state(ema.state_dict(), ck["ema"])
    assert not torch.equal(ema.state_dict()["action_out.weight"], raw.state_dict()["action_out.weight"])
    # stats stored in the checkpoint are the dataset's
    ds = DemoDataset(files(demo_dir), horizon=cfg.policy.horizon, embeddings=emb)
    exp = ds.norm_stats()
    np.testing.assert_allclose(ck["norm_stats"]["action_min"], exp.action_min, rtol=1e-6)
    np.testing.assert_allclose(raw.normalizer.action_max.numpy(), exp.action_max, rtol=1e-6)
    # save -> load -> save gives identical tensors
    torch.save(ck, tmp_path / "copy.pt")
    _assert_same_state(load_checkpoint(tmp_path / "copy.pt"), ck)
    log = pd.read_csv(out / "log.csv")
    assert list(log.columns)[:3] == ["step", "loss", "lr"] and len(log) == 3


def test_same_seed_same_weights(demo_dir, emb, tmp_path, monkeypatch, capsys):
    """Also: progress reports (a: one per step, b: off) change neither weights nor log."""
    cfg = cfg_for(demo_dir, "ect_loss", steps=3)
    monkeypatch.setenv("ECTLAB_PROGRESS", "1")
    monkeypatch.setenv("ECTLAB_PROGRESS_INTERVAL", "0")
    train(cfg, tmp_path / "a", embeddings=emb)
    lines = [ln for ln in capsys.readouterr().err.splitlines() if ln.startswith(f"train {tmp_path / 'a'}:")]
    assert [ln.split("|")[-1].split()[0] for ln in lines] == ["0/3", "1/3", "2/3", "3/3"]
    assert "loss=" in lines[-1]
    monkeypatch.setenv("ECTLAB_PROGRESS", "0")
    train(cfg, tmp_path / "b", embeddings=emb)
    assert capsys.readouterr().err == ""
    train(cfg.replace(seed=1), tmp_path / "c", embeddings=emb)
    a, b, c = (load_checkpoint(tmp_path / n / "policy.pt")["model"] for n in "abc")
    _assert_same_state(a, b)
    assert (tmp_path / "a" / "log.csv").read_bytes() == (tmp_path / "b" / "log.csv").read_bytes()
    assert not all(torch.equal(a[k], c[k]) for k in a)


def test_loss_decreases(demo_dir, emb, tmp_path):
    cfg = cfg_for(demo_dir, "standard", steps=50, batch_size=16, lr=3e-3, warmup_steps=5, ema_decay=0.0)
    train(cfg, tmp_path / "run", embeddings=emb)
    log = pd.read_csv(tmp_path / "run" / "log.csv")
    first, last = log["loss"][:10].mean(), log["loss"][-10:].mean()
    assert last < 0.7 * first, (first, last)


def test_ect_data_without_index_and_relative_paths(demo_dir, emb, tmp_path):
    cfg = cfg_for(demo_dir, "ect_data", pair_index=None, counterpart_files=files(demo_dir, cp=True))
    data = build_training_data(cfg, embeddings=emb)
    assert data.n_counterpart_demos == 5 and data.dataset.num_demos == 10
    # pair-index paths relative to the index's directory are resolved
    index = pd.read_csv(demo_dir / "pairs.csv")
    index["source_file"] = [p.rsplit("/", 1)[-1] for p in index["source_file"]]
    index["counterpart_file"] = [p.rsplit("/", 1)[-1] for p in index["counterpart_file"]]
    index.to_csv(demo_dir / "pairs_rel.csv", index=False)
    rel = build_training_data(cfg_for(demo_dir, "ect_loss", pair_index=str(demo_dir / "pairs_rel.csv")),
                              embeddings=emb)
    assert rel.sampler.num_pairs == 5


def test_natural_pairs_train_and_decode(demo_dir, emb, tmp_path):
    fa, fb = files(demo_dir)
    natural = pd.DataFrame([
        {"suite": "synth", "task": "task_a", "instruction": INSTR[0], "source_file": fa, "source_demo": a,
         "counterpart_file": fa, "counterpart_demo": b, "transform": "natural"}
        for a, b in (("demo_0", "demo_1"), ("demo_1", "demo_0"), ("demo_2", "demo_0"))])
    natural.to_csv(tmp_path / "natural.csv", index=False)
    cfg = cfg_for(demo_dir, "ect_loss", pair_index=str(tmp_path / "natural.csv"), steps=2)
    r = train(cfg, tmp_path / "run", embeddings=emb)
    assert r["n_pairs"] == 3 and r["n_counterpart_demos"] == 0
    policy = load_policy(tmp_path / "run" / "policy.pt")
    ds = DemoDataset([fa], horizon=cfg.policy.horizon, embeddings=emb)
    acts = policy.sample_actions(ds.get_batch(np.arange(3)), generator=torch.Generator().manual_seed(0))
    assert acts.shape == (3, cfg.policy.horizon, 7) and torch.isfinite(acts).all()
    stats = DemoDataset(files(demo_dir), horizon=cfg.policy.horizon, embeddings=emb).norm_stats()
    lo, hi = torch.tensor(stats.action_min).float(), torch.tensor(stats.action_max).float()
    assert (acts >= lo - 1e-6).all() and (acts <= hi + 1e-6).all()


def test_same_basename_in_two_directories(tmp_path, emb):
    """Originals and counterparts may share file names (demos/goal_00.hdf5, counterparts/goal_00.hdf5)."""
    (tmp_path / "demos").mkdir()
    (tmp_path / "cps").mkdir()
    src = write_synthetic_demos(tmp_path / "demos" / "t.hdf5", 2, [6, 8], 32, instruction=INSTR[0])
    idx = write_mirrored_counterparts(src, tmp_path / "cps" / "t.hdf5", length_delta=1)
    idx.to_csv(tmp_path / "pairs.csv", index=False)
    for mode in ("ect_data", "ect_loss"):
        cfg = debug_config(mode=mode, original_files=(str(src),), pair_index=str(tmp_path / "pairs.csv"), threads=1)
        data = build_training_data(cfg, embeddings=emb)
        assert (data.n_original_demos, data.n_counterpart_demos) == (2, 2)
    ps = data.sampler
    assert {data.dataset.demos[i].file for i in ps.cp_demo} == {str(tmp_path / "cps" / "t.hdf5")}


def test_write_subsets_nested_and_capped(tmp_path):
    import json

    from ectlab.training.subsets import write_subsets
    from ectlab.training.synthetic import write_synthetic_demos
    paths = []
    for k in range(2):
        p = tmp_path / f"task{k}.hdf5"
        write_synthetic_demos(p, n_demos=12, lengths=4, image_size=8)
        paths.append(str(p))
    out = write_subsets(paths, str(tmp_path / "s.json"), [25, 50, 100], demos_per_task=8, seed=3)
    assert json.load(open(tmp_path / "s.json")) == out
    for p in paths:
        s25, s50, s100 = (set(out[k][p]) for k in ("25", "50", "100"))
        assert len(s100) == 8 and len(s50) == 4 and len(s25) == 2
        assert s25 <= s50 <= s100
    again = write_subsets(paths, str(tmp_path / "t.json"), [25, 50, 100], demos_per_task=8, seed=3)
    assert again == out
    other = write_subsets(paths, str(tmp_path / "u.json"), [100], demos_per_task=8, seed=4)
    assert other["100"] != out["100"]


def test_non_finite_loss_stops_with_model_and_update(demo_dir, emb, tmp_path, monkeypatch):
    import sys
    T = sys.modules["ectlab.training.train"]         # the package re-exports the function train()
    real = T.train_step

    def poisoned(*args, **kw):
        out = real(*args, **kw)
        if args[-1] == 2:                      # the third update (0-based step 2)
            out["loss"] = float("nan")
        return out
    monkeypatch.setattr(T, "train_step", poisoned)
    cfg = cfg_for(demo_dir, steps=5, checkpoint_every=2)
    with pytest.raises(T.NonFiniteLossError, match=r"non-finite training loss nan .* at update 3; stopped, the "
                                                    r"last good checkpoint \(update 2\) is kept"):
        train(cfg, tmp_path / "run", embeddings=emb)
    assert load_checkpoint(tmp_path / "run" / "policy.pt")["step"] == 2
    assert pd.read_csv(tmp_path / "run" / "log.csv")["step"].tolist() == [1, 2]


def test_corrupt_inputs_are_named_by_path(demo_dir, emb, tmp_path):
    import shutil

    from ectlab.data.demos import DemoFileError
    from ectlab.language.embeddings import load_embeddings
    d = tmp_path / "demos"
    shutil.copytree(demo_dir, d)
    bad = files(d)[1]
    with open(bad, "r+b") as f:
        f.truncate(2000)
    with pytest.raises(DemoFileError, match=f"corrupt or not HDF5: {bad}"):
        train(cfg_for(d, steps=1), tmp_path / "run", embeddings=emb)
    npz = tmp_path / "embeddings.npz"
    npz.write_bytes(b"PK\x03\x04 not really a zip")
    with pytest.raises(ValueError, match=f"embeddings file is corrupt .*: {npz}"):
        load_embeddings(npz)


_KILLED_TRAIN = """
import json, sys
import numpy as np
from ectlab.training.config import TrainConfig
from ectlab.training.train import train
cfg = TrainConfig.from_dict(json.load(open(sys.argv[1])))
z = np.load(sys.argv[2])
train(cfg, sys.argv[3], embeddings=dict(zip(z["texts"].tolist(), z["embeddings"])))
"""


def test_kill9_after_a_checkpoint_resumes_from_it(demo_dir, emb, tmp_path, capsys):
    """A training process killed with SIGKILL once its first checkpoint (update 2 of 4) is
    on disk -- held there by ECTLAB_FAULT_HOLD, so the kill does not race the run -- is
    resumed from that checkpoint by the next call (which says so) and ends bit-identical
    to an uninterrupted run: weights, optimizer, RNG states, log."""
    import json
    import os
    import signal
    import subprocess
    import sys
    cfg = cfg_for(demo_dir, "standard", steps=4, checkpoint_every=2)
    train(cfg, tmp_path / "straight", embeddings=emb)
    (tmp_path / "cfg.json").write_text(json.dumps(cfg.to_dict()))
    np.savez(tmp_path / "emb.npz", texts=np.array(list(emb)), embeddings=np.stack(list(emb.values())))
    out = tmp_path / "killed"
    env = {**os.environ, "ECTLAB_FAULT_HOLD": "train_checkpoint"}
    proc = subprocess.Popen([sys.executable, "-c", _KILLED_TRAIN, str(tmp_path / "cfg.json"),
                             str(tmp_path / "emb.npz"), str(out)], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    try:
        line = ""
        while "ECTLAB_FAULT_HOLD: holding at train_checkpoint" not in line:
            line = proc.stdout.readline()
            assert line or proc.poll() is None, "the training process ended without holding"
        assert (out / "policy.pt").is_file()
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    assert proc.returncode == -signal.SIGKILL
    assert load_checkpoint(out / "policy.pt")["step"] == 2
    assert pd.read_csv(out / "log.csv")["step"].tolist() == [1, 2]
    capsys.readouterr()
    r = train(cfg, out, embeddings=emb)
    assert f"{out / 'policy.pt'}: resumed from update 2 of 4" in capsys.readouterr().out
    assert r["start_step"] == 2 and r["end_step"] == 4
    a, b = load_checkpoint(tmp_path / "straight" / "policy.pt"), load_checkpoint(out / "policy.pt")
    for key in ("model", "ema", "optimizer", "scheduler", "step", "rng", "norm_stats"):
        _assert_same_state(a[key], b[key])
    assert (out / "log.csv").read_bytes() == (tmp_path / "straight" / "log.csv").read_bytes()


def test_fault_hold_points_are_checked(monkeypatch):
    from ectlab.run import job as J
    monkeypatch.setenv("ECTLAB_FAULT_HOLD", "evaluate:train_checkpoint")
    monkeypatch.setattr(J, "_RULE", "train")
    J.fault_hold("train_checkpoint", "not this rule's")          # returns: the hold is for rule evaluate only
    monkeypatch.setenv("ECTLAB_FAULT_HOLD", "train_chekpoint")
    with pytest.raises(ValueError, match=r"unknown point\(s\) \['train_chekpoint'\]"):
        J.fault_hold("train_checkpoint", "")
    with pytest.raises(ValueError, match="unknown fault-hold point 'nowhere'"):
        J.fault_hold("nowhere", "")


# A training process that writes every log row through to disk at once (as a full buffer
# does in a long checkpoint interval) and stops after writing row ``argv[4]`` -- between two
# checkpoints -- printing a line and waiting there to be killed.  The write-through writer
# is set in the child process only, through the module's ``csv`` name.
_HELD_MID_INTERVAL = """
import csv, json, sys, time, types
import numpy as np
import ectlab.training.train
from ectlab.training.config import TrainConfig
T = sys.modules["ectlab.training.train"]       # the module (the package's name "train" is the function)
hold = int(sys.argv[4])
class Writer:
    def __init__(self, f):
        self.f, self.w = f, csv.writer(f)
    def writerows(self, rows):
        self.w.writerows(rows)
    def writerow(self, row):
        self.w.writerow(row)
        self.f.flush()
        if row[0] == hold:
            print("holding after log row", hold, flush=True)
            while True:
                time.sleep(3600)
T.csv = types.SimpleNamespace(reader=csv.reader, writer=Writer)
cfg = TrainConfig.from_dict(json.load(open(sys.argv[1])))
z = np.load(sys.argv[2])
T.train(cfg, sys.argv[3], embeddings=dict(zip(z["texts"].tolist(), z["embeddings"])))
"""


def _kill_between_checkpoints(cfg, emb, tmp_path, out, hold):
    """Run ``cfg`` into ``out`` in a child process, SIGKILL it once log row ``hold`` is on disk."""
    import os
    import signal
    import subprocess
    import sys
    (tmp_path / "cfg.json").write_text(json.dumps(cfg.to_dict()))
    np.savez(tmp_path / "emb.npz", texts=np.array(list(emb)), embeddings=np.stack(list(emb.values())))
    proc = subprocess.Popen([sys.executable, "-c", _HELD_MID_INTERVAL, str(tmp_path / "cfg.json"),
                             str(tmp_path / "emb.npz"), str(out), str(hold)], env=dict(os.environ),
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        seen, line = [], ""
        while f"holding after log row {hold}" not in line:
            line = proc.stdout.readline()
            seen.append(line)
            assert line or proc.poll() is None, "the training process ended without holding:\n" + "".join(seen)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    assert proc.returncode == -signal.SIGKILL


@pytest.mark.parametrize("validate", [False, True], ids=["log", "log_and_validation"])
def test_kill9_between_checkpoints_trims_rows_past_the_checkpoint(demo_dir, emb, tmp_path, capsys, validate):
    """SIGKILL between two checkpoints (update 3 of 6 checkpointed, log rows 4 and 5 -- and,
    validating every update, validation row 4 -- already on disk): the next call resumes from
    update 3 (not from scratch), drops the rows past it, rewrites them once, and ends
    bit-identical to an uninterrupted run: weights, optimizer, RNG states, log.csv and
    validation.json byte for byte."""
    kw = dict(steps=6, checkpoint_every=3)
    if validate:
        kw.update(original_demos=(("demo_0", "demo_1"), ("demo_0",)), heldout_demos=(("demo_2",), ("demo_1",)),
                  validate_every=1)
    cfg = cfg_for(demo_dir, "standard", **kw)
    straight = tmp_path / "straight"
    train(cfg, straight, embeddings=emb)
    out = tmp_path / "killed"
    _kill_between_checkpoints(cfg, emb, tmp_path, out, hold=5)
    assert load_checkpoint(out / "policy.pt")["step"] == 3
    assert pd.read_csv(out / "log.csv")["step"].tolist() == [1, 2, 3, 4, 5]      # rows past the checkpoint
    if validate:
        assert [r["step"] for r in json.loads((out / "validation.json").read_text())] == [1, 2, 3, 4]
    capsys.readouterr()
    r = train(cfg, out, embeddings=emb)
    printed = capsys.readouterr().out
    assert f"{out / 'policy.pt'}: resumed from update 3 of 6" in printed and "from scratch" not in printed
    assert r["start_step"] == 3 and r["end_step"] == 6 and r["fresh_reason"] is None
    assert pd.read_csv(out / "log.csv")["step"].tolist() == [1, 2, 3, 4, 5, 6]
    a, b = load_checkpoint(straight / "policy.pt"), load_checkpoint(out / "policy.pt")
    for key in ("model", "ema", "optimizer", "scheduler", "step", "rng", "norm_stats"):
        _assert_same_state(a[key], b[key])
    assert (out / "log.csv").read_bytes() == (straight / "log.csv").read_bytes()
    if validate:
        assert [r["step"] for r in json.loads((out / "validation.json").read_text())] == [1, 2, 3, 4, 5, 6]
        assert (out / "validation.json").read_bytes() == (straight / "validation.json").read_bytes()


@pytest.mark.parametrize("cut", ["step_digit", "half_the_columns"])
def test_a_torn_last_log_row_is_dropped_on_resume(demo_dir, emb, tmp_path, cut):
    """A kill in the middle of writing row 11 (checkpoint at update 10) leaves a partial last
    line without newline -- cut after its first digit ("1", which reads as a step <= 10) or
    after half its columns; the resumed log is clean and equal, byte for byte, to an
    uninterrupted run's."""
    cfg = cfg_for(demo_dir, "standard", steps=12)
    straight = tmp_path / "straight"
    train(cfg, straight, embeddings=emb)
    out = tmp_path / "torn"
    assert train(cfg, out, embeddings=emb, max_steps=10)["end_step"] == 10
    row11 = (straight / "log.csv").read_bytes().splitlines()[11]
    assert row11.startswith(b"11,")
    torn = row11[:1] if cut == "step_digit" else b",".join(row11.split(b",")[:3])
    with (out / "log.csv").open("ab") as f:
        f.write(torn)
    r = train(cfg, out, embeddings=emb)
    assert r["start_step"] == 10 and r["end_step"] == 12
    assert pd.read_csv(out / "log.csv")["step"].tolist() == list(range(1, 13))
    assert (out / "log.csv").read_bytes() == (straight / "log.csv").read_bytes()
    _assert_same_state(load_checkpoint(straight / "policy.pt")["model"], load_checkpoint(out / "policy.pt")["model"])


def test_a_fresh_start_removes_an_earlier_runs_validation_rows(demo_dir, emb, tmp_path):
    """A run that starts from scratch (no checkpoint, or one it may not resume) deletes an
    earlier run's validation.json at once: else a kill before its first validation and a
    resume would read the old run's rows back as its own."""
    out = tmp_path / "run"
    out.mkdir()
    (out / "validation.json").write_text('[{"step": 1, "heldout_loss": 123.0}]')
    r = train(cfg_for(demo_dir, steps=2), out, embeddings=emb, max_steps=1)
    assert r["start_step"] == 0 and not (out / "validation.json").exists()
