"""Natural pairs (same instruction, different layout, linear time warp) and the
"original data + ECT loss" method (``original_ect_loss``) that trains on them."""
from __future__ import annotations

import json
import math

import h5py
import numpy as np
import pandas as pd
import pytest
import torch

from ectlab.config import ConfigError, validate_config
from ectlab.policy import make_policy
from ectlab.training import (PairSampler, TrainConfig, build_natural_pairs, build_training_data, debug_config,
                             ect_pair_loss, linear_time_warp, train, write_natural_pairs)
from ectlab.training.natural_pairs import (DEFAULT_MIN_DISPLACEMENT, NATURAL_PAIR_COLUMNS, goal_entities,
                                           layout_displacement, read_demo_layouts)
from ectlab.training.pipeline import grid_train_config
from ectlab.training.synthetic import write_mirrored_counterparts, write_synthetic_demos

torch.set_num_threads(1)

PICK = "pick up the bowl and place it on the plate"
OPEN = "open the drawer of the cabinet"
REACH = "reach the red square"


def _set_layouts(path, layouts, goals):
    """Rewrite the initial-scene attrs of a demo file: ``layouts[i]`` for demo_i ({name: (x, y)})."""
    with h5py.File(path, "a") as f:
        for i, lay in enumerate(layouts):
            g = f["data"][f"demo_{i}"]
            g.attrs["layout"] = json.dumps({k: [float(x), float(y), 0.0] for k, (x, y) in lay.items()})
            g.attrs["goals"] = json.dumps([list(x) for x in goals])


@pytest.fixture(scope="module")
def layout_files(tmp_path_factory):
    """Two layouts of one pick-and-place instruction (original and y-mirror, a few mm of
    placement noise each, a distractor moved far in one demo), plus a drawer task whose
    two demos have the cabinet in different places."""
    d = tmp_path_factory.mktemp("layouts")
    rng = np.random.default_rng(5)
    goals = [("on", "bowl", "plate")]

    def layout(sign, mug=(-0.1, 0.0)):
        jit = lambda: rng.uniform(-0.01, 0.01, 2)  # noqa: E731
        return {"bowl": tuple(np.array([0.10, 0.15 * sign]) + jit()),
                "plate": tuple(np.array([0.0, -0.10 * sign]) + jit()), "mug": mug}

    a = write_synthetic_demos(d / "pick_a.hdf5", 3, [10, 14, 8], 32, task="pick", instruction=PICK, seed=1)
    _set_layouts(a, [layout(1), layout(1), layout(1, mug=(-0.1, 0.25))], goals)
    b = write_synthetic_demos(d / "pick_b.hdf5", 3, [12, 9, 16], 32, task="pick", instruction=PICK, seed=2)
    _set_layouts(b, [layout(-1), layout(-1), layout(-1)], goals)
    c = write_synthetic_demos(d / "open.hdf5", 2, [11, 7], 32, task="open", instruction=OPEN, seed=3)
    _set_layouts(c, [{"cabinet": (0.2, 0.2), "plate": (0.0, 0.0)}, {"cabinet": (0.2, -0.2), "plate": (0.0, 0.0)}],
                 [("open", "cabinet")])
    return [str(a), str(b), str(c)]


@pytest.fixture(scope="module")
def reach_files(tmp_path_factory):
    """Synthetic reaching demos: every demo has its own target (its layout), two files of one
    instruction and one of another, lengths differing so that the time warp matters."""
    d = tmp_path_factory.mktemp("reach")
    return [str(write_synthetic_demos(d / "reach_a.hdf5", 3, [10, 13, 7], 32, task="reach", instruction=REACH,
                                      seed=11)),
            str(write_synthetic_demos(d / "reach_b.hdf5", 3, [9, 15, 12], 32, task="reach", instruction=REACH,
                                      seed=12)),
            str(write_synthetic_demos(d / "open.hdf5", 2, [8, 11], 32, task="open", instruction=OPEN, seed=13))]


@pytest.fixture(scope="module")
def emb():
    rng = np.random.default_rng(0)
    return {s: (v / np.linalg.norm(v)).astype(np.float32) for s, v in
            ((s, rng.normal(size=384)) for s in (PICK, OPEN, REACH))}


def _attrs(path, demo):
    with h5py.File(path, "r") as f:
        g = f["data"][demo]
        return (str(g.attrs["instruction"]), json.loads(g.attrs["layout"]),
                json.loads(g.attrs["goals"]) if "goals" in g.attrs else None, int(g.attrs["num_samples"]))


def _goal_displacement(la, lb, goals):
    """Independent re-implementation of the documented rule's distance."""
    names = set(la) if goals is None else {x for g in goals for x in (g[1:] if g[0] in ("on", "in") else g[1:2])}
    return max(math.hypot(la[n][0] - lb[n][0], la[n][1] - lb[n][1]) for n in names)


# ----------------------------------------------------------------------------- the rule
def test_pairs_share_instruction_differ_in_layout_never_self(layout_files):
    df = build_natural_pairs(layout_files, seed=0)
    assert tuple(df.columns) == NATURAL_PAIR_COLUMNS and (df["transform"] == "natural").all()
    assert (df["time_warp"] == "linear").all()
    a, b, c = layout_files
    for r in df.itertuples():
        ia, la, ga, ta = _attrs(r.source_file, r.source_demo)
        ib, lb, gb, tb = _attrs(r.counterpart_file, r.counterpart_demo)
        assert ia == ib == r.instruction
        assert (r.source_file, r.source_demo) != (r.counterpart_file, r.counterpart_demo)
        d = _goal_displacement(la, lb, ga)
        assert d > DEFAULT_MIN_DISPLACEMENT and math.isclose(r.displacement, d, abs_tol=1e-6)
        assert (r.source_length, r.counterpart_length) == (ta, tb)
        # the original layout pairs only with its mirror: placement noise and a moved
        # distractor (the mug of pick_a/demo_2) do not make a different layout
        if r.source_file in (a, b):
            assert {r.source_file, r.counterpart_file} == {a, b}
        else:
            assert r.counterpart_file == c
    # one partner per demo, and every demo had a candidate: each is a source exactly once
    assert len(df) == 8 and not df.duplicated(["source_file", "source_demo"]).any()
    # a threshold above the mirror offset leaves the pick demos unpaired (the cabinet moved 0.4 m)
    far = build_natural_pairs(layout_files, seed=0, min_displacement=0.35)
    assert set(far["instruction"]) == {OPEN} and len(far) == 2


def test_candidates_are_exactly_the_rule(reach_files):
    """With several partners per demo, each anchor gets min(k, #candidates) distinct
    partners, and the candidates are exactly the same-instruction, farther-than-threshold demos."""
    thr = 0.8
    lays = read_demo_layouts(reach_files)
    df = build_natural_pairs(reach_files, seed=3, min_displacement=thr, partners_per_demo=2)
    for x in lays:
        cands = {(y.file, y.name) for y in lays if y.instruction == x.instruction and y is not x
                 and _goal_displacement(x.positions, y.positions, None) > thr}
        got = df[(df["source_file"] == x.file) & (df["source_demo"] == x.name)]
        part = set(zip(got["counterpart_file"], got["counterpart_demo"]))
        assert len(part) == len(got) == min(2, len(cands)) and part <= cands


def test_goal_entities_and_layout_errors(layout_files, tmp_path):
    assert goal_entities([("on", "bowl", "plate"), ("open", "cabinet")]) == ("bowl", "cabinet", "plate")
    assert goal_entities([("at", "cube", "table_center")]) == ("cube",)
    with pytest.raises(ValueError, match="unknown goal predicate"):
        goal_entities([("near", "cube", "plate")])
    lays = read_demo_layouts(layout_files)
    assert lays[0].goal_entities == ("bowl", "plate") and lays[0].length == 10
    assert layout_displacement(lays[0], lays[2]) < 0.03 < layout_displacement(lays[0], lays[3])
    # a same-instruction demo lacking a goal object is named
    bad = write_synthetic_demos(tmp_path / "bad.hdf5", 1, 6, 32, instruction=PICK)
    _set_layouts(bad, [{"bowl": (0.3, 0.0)}], [("on", "bowl", "plate")])
    with pytest.raises(ValueError, match=r"bad\.hdf5/demo_0: layout has no 'plate'"):
        build_natural_pairs([layout_files[0], str(bad)], seed=0)
    # a demo without a layout attr is named
    with h5py.File(bad, "a") as f:
        del f["data/demo_0"].attrs["layout"]
    with pytest.raises(ValueError, match=r"bad\.hdf5/demo_0: no 'layout' attr"):
        read_demo_layouts([bad])
    with pytest.raises(ValueError, match="partners_per_demo"):
        build_natural_pairs(layout_files, seed=0, partners_per_demo=0)


def test_pair_index_is_deterministic_for_a_seed(reach_files, tmp_path):
    sub = {"100": {f: [f"demo_{i}" for i in range(n)] for f, n in zip(reach_files, (3, 3, 2))}}
    (tmp_path / "subsets.json").write_text(json.dumps(sub))
    for name, seed in (("a", 0), ("b", 0), ("c", 1)):
        write_natural_pairs(reach_files, str(tmp_path / "subsets.json"), str(tmp_path / f"{name}.csv"),
                            scale=100, seed=seed, partners_per_demo=1)
    a, b, c = ((tmp_path / f"{n}.csv").read_bytes() for n in "abc")
    assert a == b
    assert a != c            # another seed draws other partners (fixed seeds: not a chance outcome)
    assert len(pd.read_csv(tmp_path / "a.csv")) == 8


def test_write_natural_pairs_uses_the_subset_only(reach_files, tmp_path):
    """Held-out demos (not in the scale's pool) are never anchors or partners."""
    sub = {"100": {reach_files[0]: ["demo_0", "demo_2"], reach_files[1]: ["demo_1"], reach_files[2]: ["demo_0"]},
           "heldout": {reach_files[0]: ["demo_1"], reach_files[1]: ["demo_0", "demo_2"], reach_files[2]: ["demo_1"]}}
    (tmp_path / "subsets.json").write_text(json.dumps(sub))
    df = write_natural_pairs(reach_files, str(tmp_path / "subsets.json"), str(tmp_path / "p.csv"), scale=100, seed=0)
    used = set(zip(df["source_file"], df["source_demo"])) | set(zip(df["counterpart_file"], df["counterpart_demo"]))
    assert used <= {(f, n) for f, ns in sub["100"].items() for n in ns}
    assert len(df) == 3                         # reach: three pool demos pair up; open: one demo, no partner
    with pytest.raises(ValueError, match="no subset for scale 50"):
        write_natural_pairs(reach_files, str(tmp_path / "subsets.json"), str(tmp_path / "q.csv"), scale=50, seed=0)


# ----------------------------------------------------------------------------- time warp
@pytest.mark.parametrize("ta,tb", [(10, 14), (14, 10), (7, 7), (1, 5), (5, 1), (2, 30)])
def test_linear_time_warp_endpoints_and_monotone(ta, tb):
    t = np.arange(ta)
    w = linear_time_warp(t, np.full(ta, ta), np.full(ta, tb))
    assert w[0] == 0 and w[-1] == (tb - 1 if ta > 1 else 0)
    assert (np.diff(w) >= 0).all() and w.min() >= 0 and w.max() <= tb - 1
    if tb <= ta:                                # compressing: every partner frame is used
        assert set(w.tolist()) == set(range(tb))


def test_sampler_applies_the_warp_and_checks_the_index(reach_files, emb, tmp_path):
    from ectlab.training import DemoDataset
    df = build_natural_pairs(reach_files, seed=0)
    ds = DemoDataset(reach_files, horizon=4, embeddings=emb)
    ps = PairSampler(df, ds, 16, seed=0)
    for _ in range(10):
        s, c = ps.sample_pairs()
        for rs, rc in zip(s, c):
            a, b = ds.demos[int(ds.example_demo[rs])], ds.demos[int(ds.example_demo[rc])]
            ts = int(ds.example_t[rs])
            assert int(ds.example_t[rc]) == int(linear_time_warp(np.array([ts]), np.array([a.length]),
                                                                  np.array([b.length]))[0])
    stale = df.copy()
    stale.loc[0, "counterpart_length"] = int(stale.loc[0, "counterpart_length"]) + 1
    msg = r"pair row 0: counterpart_length = \d+ but demo_\d of .*reach_.\.hdf5 has \d+ timesteps \(stale"
    with pytest.raises(ValueError, match=msg):
        PairSampler(stale, ds, 16, seed=0)
    other = df.assign(time_warp="dtw")
    with pytest.raises(ValueError, match="unknown time_warp 'dtw'"):
        PairSampler(other, ds, 16, seed=0)


# ----------------------------------------------------------------------------- original_ect_loss
def _natural_cfg(files, index, **kw):
    base = dict(mode="original_ect_loss", original_files=tuple(files),
                pair_index=None if index is None else str(index), threads=1,
                batch_size=8)
    base.update(kw)
    return debug_config(**base)


def test_original_ect_loss_batches_are_natural_pairs_of_originals(reach_files, emb, tmp_path):
    df = build_natural_pairs(reach_files, seed=0)
    df.to_csv(tmp_path / "natural.csv", index=False)
    cfg = _natural_cfg(reach_files, tmp_path / "natural.csv")
    data = build_training_data(cfg, embeddings=emb)
    ds, ps = data.dataset, data.sampler
    assert data.n_counterpart_demos == 0 and data.n_original_demos == ds.num_demos == 8
    assert isinstance(ps, PairSampler) and ps.num_pairs == len(df) == 8
    pairs = {((r.source_file, r.source_demo), (r.counterpart_file, r.counterpart_demo)) for r in df.itertuples()}
    originals = set(reach_files)
    rows = ps.sample()
    assert rows.shape == (8,)
    for rs, rc in zip(rows[:4], rows[4:]):
        a, b = ds.demos[int(ds.example_demo[rs])], ds.demos[int(ds.example_demo[rc])]
        assert a.file in originals and b.file in originals           # only original demonstrations
        assert ((a.file, a.name), (b.file, b.name)) in pairs and a.instruction == b.instruction
        la, lb = _attrs(a.file, a.name)[1], _attrs(b.file, b.name)[1]
        assert _goal_displacement(la, lb, None) > DEFAULT_MIN_DISPLACEMENT
    # the two halves of every pair share the flow-matching noise and time in the update
    torch.manual_seed(0)
    policy = make_policy(cfg.policy)
    policy.set_norm_stats(ds.norm_stats())
    batch = ds.get_batch(rows, torch.Generator().manual_seed(0), cfg.shift_pad)
    out = ect_pair_loss(policy, batch, torch.Generator().manual_seed(1))
    assert torch.equal(out.noise[:4], out.noise[4:]) and torch.equal(out.t[:4], out.t[4:])
    assert not torch.equal(out.noise[0], out.noise[1])
    torch.testing.assert_close(out.loss, (out.per_example[:4] + out.per_example[4:]).mean())


def test_original_ect_loss_trains_a_few_steps(reach_files, emb, tmp_path):
    build_natural_pairs(reach_files, seed=0).to_csv(tmp_path / "natural.csv", index=False)
    cfg = _natural_cfg(reach_files, tmp_path / "natural.csv", steps=3)
    r = train(cfg, tmp_path / "run", embeddings=emb)
    assert r["end_step"] == 3 and r["n_pairs"] == 8 and r["n_counterpart_demos"] == 0
    log = pd.read_csv(tmp_path / "run" / "log.csv")
    assert log["step"].tolist() == [1, 2, 3] and np.isfinite(log["loss"]).all()
    # the pair sum is twice the per-example mean (the ECT loss, not the standard one)
    np.testing.assert_allclose(log["loss"], 2 * log["example_loss"], rtol=1e-5)
    assert TrainConfig.from_dict(json.loads((tmp_path / "run" / "config.json").read_text())) == cfg


def test_original_ect_loss_refuses_non_original_partners(reach_files, emb, tmp_path):
    df = build_natural_pairs(reach_files, seed=0)
    df.to_csv(tmp_path / "natural.csv", index=False)
    # a partner outside the selection (e.g. held out) would be trained on: refused
    src = df.iloc[0]
    drop = int(str(src["counterpart_demo"]).split("_")[1])
    sel = tuple(tuple(f"demo_{i}" for i in range(n) if not (f == src["counterpart_file"] and i == drop))
                for f, n in zip(reach_files, (3, 3, 2)))
    with pytest.raises(ValueError, match="partner outside them"):
        build_training_data(_natural_cfg(reach_files, tmp_path / "natural.csv", original_demos=sel), embeddings=emb)
    # constructed counterparts are not natural pairs
    cp = write_mirrored_counterparts(reach_files[0], tmp_path / "cp.hdf5")
    cp.to_csv(tmp_path / "constructed.csv", index=False)
    with pytest.raises(ValueError, match="partner outside them"):
        build_training_data(_natural_cfg(reach_files, tmp_path / "constructed.csv"), embeddings=emb)
    with pytest.raises(ValueError, match="counterpart_files must be empty"):
        _natural_cfg(reach_files, tmp_path / "natural.csv", counterpart_files=(str(tmp_path / "cp.hdf5"),))
    with pytest.raises(ValueError, match="original_ect_loss needs an even batch_size and a pair_index"):
        _natural_cfg(reach_files, None)
    # an index without a pair among the selection says what the rule found
    df.iloc[:0].to_csv(tmp_path / "empty.csv", index=False)
    with pytest.raises(ValueError, match="no same-instruction demos in different layouts"):
        build_training_data(_natural_cfg(reach_files, tmp_path / "empty.csv"), embeddings=emb)


def test_grid_config_and_schema(reach_files, tmp_path):
    sub = {"100": {f: ["demo_0", "demo_1"] for f in reach_files},
           "heldout": {f: [] for f in reach_files}}
    (tmp_path / "subsets.json").write_text(json.dumps(sub))
    kw = dict(arch="prefix", scale=100, seed=0, demo_files=reach_files, subsets=str(tmp_path / "subsets.json"),
              embeddings="emb.npz", pair_index="constructed.csv", image_size=32, steps=4, batch_size=8, lr=1e-3,
              warmup_steps=1, ema_decay=0.9, horizon=4, checkpoint_every=0, device="cpu", threads=1)
    cfg = grid_train_config(method="original_ect_loss", natural_pairs="natural.csv", **kw)
    assert cfg.mode == "original_ect_loss" and cfg.pair_index == "natural.csv"
    with pytest.raises(ValueError, match="needs a natural pair index"):
        grid_train_config(method="original_ect_loss", **kw)
    # the other methods are unchanged by the natural index
    for method, want in (("standard", None), ("ect_loss", "constructed.csv")):
        assert grid_train_config(method=method, natural_pairs="natural.csv", **kw) == \
            grid_train_config(method=method, **kw)
        assert grid_train_config(method=method, **kw).pair_index == want
    grid = [{"arch": "prefix", "method": "original_ect_loss", "scale": 100, "seeds": [0]}]
    out = validate_config({"training": {"grid": grid}})
    assert out["training"]["natural_pairs"] == {"min_displacement": 0.06, "partners_per_demo": 1}
    with pytest.raises(ConfigError, match="partners_per_demo"):
        validate_config({"training": {"natural_pairs": {"partners_per_demo": 0}}})
