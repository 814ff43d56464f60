"""The fixed-budget layout study (UR5e analog) and the CALVIN analog: layouts, expert
demos per layout, budgets, cells + oracle, natural pairs across layouts, the table."""
from __future__ import annotations

import json

import h5py
import numpy as np
import pandas as pd
import pytest
import torch

from ectlab.eval.cells import invalid_reason, load_episodes, save_episodes
from ectlab.eval.oracle import run_oracle
from ectlab.layout_study import budgets as B
from ectlab.layout_study import family as F
from ectlab.layout_study.cells import LAYOUT_CELLS, UNSEEN_MIN_DISTANCE, make_layout_episodes
from ectlab.layout_study.demos import generate_layout_demos
from ectlab.layout_study.pipeline import layout_train_config, pool_summary
from ectlab.layout_study.tables import layout_table, layout_table_latex, layout_table_markdown
from ectlab.stats import wilson
from ectlab.training import build_natural_pairs, build_training_data, train

SIGN = {"original": (1, 1), "mirror_x": (-1, 1), "mirror_y": (1, -1), "mirror_xy": (-1, -1)}


# ----------------------------------------------------------------------------- layouts
def test_layouts_are_the_stated_mirrors_and_valid():
    base = F.nominal_positions("original")
    assert set(base) == {*F.OBJECTS, F.BASKET}
    for lay, (sx, sy) in SIGN.items():
        pos = F.nominal_positions(lay)
        for name, (x, y) in base.items():
            assert pos[name] == pytest.approx((sx * x, sy * y), abs=1e-12)
        for obj in F.OBJECTS:
            spec = F.layout_spec(obj, lay)
            assert spec.instruction == f"pick up the {obj} and put it in the basket"
            assert spec.goals == (("in", obj, "basket"),)
            for scene in [F.nominal_scene(lay), *F.corner_scenes(lay)]:
                assert invalid_reason(scene, spec.goals) is None, (lay, obj)
    # the same instruction needs a different reach in every layout: the target or the basket
    # moves by more than the natural-pair threshold between any two layouts
    for obj in F.OBJECTS:
        for a in F.LAYOUT_NAMES:
            for b in F.LAYOUT_NAMES:
                if a < b:
                    pa, pb = F.nominal_positions(a), F.nominal_positions(b)
                    move = max(np.hypot(*np.subtract(pa[e], pb[e])) for e in (obj, F.BASKET))
                    assert move > 0.1, (obj, a, b)


def test_swap_configuration_coincides_with_the_y_mirror_only():
    from ectlab.layout_study.cells import swap_scene
    s = swap_scene(F.nominal_scene("original"))
    assert s.object("can").pos == F.nominal_scene("original").object("jar").pos
    for t in F.SWAP_PAIR:
        assert F.coinciding_layouts(s, t) == ["mirror_y"]
    assert F.coinciding_layouts(F.nominal_scene("original"), "can") == ["original"]
    assert B.swap_excluded_layouts() == ["mirror_y"]


# ----------------------------------------------------------------------------- demos
@pytest.fixture(scope="module")
def demo_files(tmp_path_factory):
    """One expert demo per (task, layout) for two objects, 32 px."""
    root = tmp_path_factory.mktemp("layout_demos")
    out = {}
    for obj in ("can", "cube"):
        for lay in F.LAYOUT_NAMES:
            task = F.task_name(obj)
            p = root / task / f"{lay}.hdf5"
            generate_layout_demos(p, task, lay, n_demos=1, max_attempts=3, seed=7, waypoint_noise=0.005,
                                  image_size=32, control_hz=20, physics_dt=0.002)
            out[(task, lay)] = str(p)
    return out


def test_expert_demonstrates_every_layout_directly(demo_files):
    for (task, lay), path in demo_files.items():
        with h5py.File(path, "r") as f:
            assert f.attrs["layout_name"] == lay and f.attrs["suite"] == "layout" and f.attrs["n_demos"] == 1
            g = f["data/demo_0"]
            assert g.attrs["layout_name"] == lay and "source_demo" not in g.attrs   # not constructed
            assert g["obs/agentview_rgb"].shape[1:] == (32, 32, 3) and g["actions"].shape[1] == 7
            assert float(g["rewards"][-1]) == 1.0
            lay_pos = json.loads(g.attrs["layout"])
            for name, (x, y) in F.nominal_positions(lay).items():
                noise = F.FIXTURE_NOISE if name == F.BASKET else F.NOISE
                assert abs(lay_pos[name][0] - x) <= noise + 1e-9 and abs(lay_pos[name][1] - y) <= noise + 1e-9
    with pytest.raises(KeyError, match="unknown layout"):
        generate_layout_demos("/tmp/x.hdf5", "layout_can", "mirror_z", 1, 1, 0, 0.0, 32, 20, 0.002)


def test_natural_pairs_pair_same_object_and_slot_across_layouts(demo_files):
    files = list(demo_files.values())
    df = build_natural_pairs(files, seed=0)
    assert len(df) == len(files)                            # every demo finds a partner
    lay_of = {p: lay for (_, lay), p in demo_files.items()}
    task_of = {p: task for (task, _), p in demo_files.items()}
    for r in df.itertuples():
        assert task_of[r.source_file] == task_of[r.counterpart_file]          # same object
        la, lb = lay_of[r.source_file], lay_of[r.counterpart_file]
        assert la != lb                                                       # another layout
        obj = F.task_object(task_of[r.source_file])
        with h5py.File(r.source_file) as f, h5py.File(r.counterpart_file) as g:
            pa = json.loads(f["data"][r.source_demo].attrs["layout"])[obj][:2]
            pb = json.loads(g["data"][r.counterpart_demo].attrs["layout"])[obj][:2]
        # same slot: the counterpart's object sits at the source's position mapped by the
        # mirror between the two layouts (up to the placement noise)
        sa, sb = np.array(SIGN[la]), np.array(SIGN[lb])
        assert np.abs(np.array(pb) - np.array(pa) * sa * sb).max() <= 2 * F.NOISE + 1e-9
        assert r.time_warp == "linear"


def test_layout_models_train_on_the_demo_files(demo_files, tmp_path):
    """The training code reads the layout files: ECT data + ECT loss over natural pairs."""
    names = {k: ["demo_0"] for k in demo_files}
    sel = {s: {demo_files[k]: v for k, v in d.items()} for s, d in
           {"multi": names, "standard": {k: v for k, v in names.items() if k[1] == "original"}}.items()}
    (tmp_path / "sel.json").write_text(json.dumps({"selections": sel}))
    build_natural_pairs(list(sel["multi"]), [sel["multi"][f] for f in sel["multi"]], seed=0).to_csv(
        tmp_path / "nat.csv", index=False)
    rng = np.random.default_rng(0)
    emb = {f"pick up the {o} and put it in the basket": (lambda v: (v / np.linalg.norm(v)).astype(np.float32))(
        rng.normal(size=384)) for o in ("can", "cube")}
    kw = dict(seed=0, selections=str(tmp_path / "sel.json"), embeddings=None, image_size=32, steps=2,
              batch_size=8, lr=1e-3, warmup_steps=1, ema_decay=0.9, horizon=4, checkpoint_every=0, device="cpu",
              threads=1, recipe={"policy": {"d_model": 32, "n_heads": 2, "n_prefix_layers": 1,
                                            "n_action_layers": 1, "vision_channels": [8, 16], "vision_groups": 4}})
    cfg = layout_train_config(model="ect_data_ect_loss", pairs=str(tmp_path / "nat.csv"), **kw)
    assert cfg.mode == "original_ect_loss" and len(cfg.original_files) == 8
    data = build_training_data(cfg, embeddings=emb)
    assert data.n_original_demos == 8 and data.n_counterpart_demos == 0 and data.sampler.num_pairs == 8
    r = train(cfg, tmp_path / "run", embeddings=emb)
    assert r["end_step"] == 2
    pool = pool_summary(tmp_path / "run" / "policy.pt")
    assert pool["n_examples"] == len(data.dataset) and pool["epochs"] == pytest.approx(2 * 8 / len(data.dataset),
                                                                                     abs=1e-4)
    # the probe table reads the trained checkpoint from its models/<model>/seed<k>/ path
    from ectlab.layout_study.probe import write_probe_table
    mdir = tmp_path / "models" / "ect_data_ect_loss" / "seed0"
    mdir.mkdir(parents=True)
    (mdir / "policy.pt").write_bytes((tmp_path / "run" / "policy.pt").read_bytes())
    texts = sorted(emb)
    np.savez(tmp_path / "emb.npz", texts=np.array(texts, dtype=np.str_), embeddings=np.stack([emb[s] for s in texts]),
             model=np.array("test"))
    probe = write_probe_table([str(mdir / "policy.pt")], str(tmp_path / "sel.json"), str(tmp_path / "emb.npz"),
                              str(tmp_path / "p.csv"), str(tmp_path / "p.md"), times=[0, 16])
    assert list(probe.model) == ["ect_data_ect_loss"] * 2 and list(probe.t) == [0, 16] and (probe.n == 8).all()
    assert probe.own_layout.between(0, 1).all() and np.allclose(probe.chance, 0.25)
    assert pd.read_csv(tmp_path / "p.csv").shape == (2, 7) and "| ect_data_ect_loss |" in (tmp_path / "p.md").read_text()
    std = layout_train_config(model="standard", pairs=None, **kw)
    assert std.mode == "standard" and len(std.original_files) == 2
    with pytest.raises(ValueError, match="pairs required"):
        layout_train_config(model="ect_data_ect_loss", pairs=None, **kw)


# ----------------------------------------------------------------------------- budgets
def _names(n_base, n_other):
    return {(t, lay): [f"demo_{i}" for i in range(n_base if lay == "original" else n_other)]
            for t in F.TASKS for lay in F.LAYOUT_NAMES}


def test_budget_split_is_exact_nested_and_seeded():
    b = 64
    need = B.demos_needed(b)
    assert need == {"original": 16, "mirror_x": 4, "mirror_y": 4, "mirror_xy": 4}
    sel = B.budget_selections(_names(20, 6), b, seed=3)
    total = {s: sum(len(v) for v in d.values()) for s, d in sel.items()}
    assert total == {"standard": b, "quarter": b // 4, "multi": b, "multi_companion": 3 * b // 4}
    for t in F.TASKS:
        assert len(sel["standard"][(t, "original")]) == b // 4
        assert set(sel["quarter"][(t, "original")]) <= set(sel["standard"][(t, "original")])
        assert sel["multi"][(t, "original")] == sel["quarter"][(t, "original")]
        for lay in F.LAYOUT_NAMES:
            assert len(sel["multi"][(t, lay)]) == b // 16
        assert (t, "mirror_y") not in sel["multi_companion"]
        assert all(sel["multi_companion"][(t, lay)] == sel["multi"][(t, lay)]
                   for lay in ("original", "mirror_x", "mirror_xy"))
        assert all(k[1] == "original" for k in sel["standard"])
    assert B.budget_selections(_names(20, 6), b, seed=3) == sel
    other = B.budget_selections(_names(20, 6), b, seed=4)
    assert other["standard"] != sel["standard"] and other["multi"] != sel["multi"]
    with pytest.raises(ValueError, match="multiple of 16"):
        B.budget_selections(_names(20, 6), 40, seed=0)
    with pytest.raises(ValueError, match=r"layout_can/mirror_x: 3 demos, the budget 64 needs 4"):
        B.budget_selections(_names(20, 3), b, seed=0)


# ----------------------------------------------------------------------------- cells + oracle
@pytest.fixture(scope="module")
def episodes():
    counts = {"id": 1, "sem": 1, "attribute": 1, "unseen_pos": 2, "unseen_obj_pos": 2, "swap": 1}
    return {c: make_layout_episodes(c, counts, seed=0, image_size=32) for c in LAYOUT_CELLS}


def test_cells_place_objects_as_stated(episodes):
    assert [len(episodes[c]) for c in LAYOUT_CELLS] == [4, 4, 2, 8, 2, 2]
    noms = [F.nominal_positions(lay) for lay in F.LAYOUT_NAMES]
    for cell in ("unseen_pos", "unseen_obj_pos"):
        for ep in episodes[cell]:
            s = ep.scene
            assert ep.counterfactual and invalid_reason(s, ep.goals) is None
            for x in (*s.fixtures, *s.objects):       # in no training layout: distance to each one
                for nom in noms:
                    assert np.hypot(x.pos[0] - nom[x.name][0], x.pos[1] - nom[x.name][1]) > UNSEEN_MIN_DISTANCE
    assert {ep.task for ep in episodes["unseen_pos"]} == set(F.TASKS)
    for ep in episodes["unseen_obj_pos"]:
        assert ep.task == "layout_jar" and ep.scene.object("jar").appearance.color == "white"
    for ep in episodes["sem"]:
        assert ep.instruction == f"pick the {F.task_object(ep.task)} and place it into the basket"
    ids = {(e.task, e.episode): e.scene_json for e in episodes["id"]}
    assert all(ids[(e.task, e.episode)] == e.scene_json for e in episodes["sem"])    # paired scenes
    white = [e.scene for e in episodes["attribute"]]
    assert white[0].object("jar").appearance.color == "white" and white[1].fixture("basket").color == "white"
    for ep in episodes["swap"]:
        assert ep.instruction == ep.source_instruction and ep.info["coinciding_layouts"] == ["mirror_y"]


def test_oracle_solves_every_cell(episodes, tmp_path):
    for cell, eps in episodes.items():
        path = save_episodes(tmp_path / f"{cell}.hdf5", eps)
        for ep in load_episodes(path):
            r = run_oracle(ep)
            assert r["success"] and r["parse_matches"], (cell, ep.key, r)


def test_episodes_are_deterministic():
    counts = {c: 1 for c in LAYOUT_CELLS}
    a = make_layout_episodes("unseen_pos", counts, seed=5, image_size=32)
    b = make_layout_episodes("unseen_pos", counts, seed=5, image_size=32)
    c = make_layout_episodes("unseen_pos", counts, seed=6, image_size=32)
    assert a == b and a[0].scene_json != c[0].scene_json


# ----------------------------------------------------------------------------- table
def _records(spec):
    rows = []
    for model, cell, k, n in spec:
        rows += [{"method": model, "cell": cell, "seed": 0, "success": i < k} for i in range(n)]
    return pd.DataFrame(rows)


def test_table_counts_companions_and_wilson():
    rec = _records([("standard", "id", 9, 10), ("standard", "swap", 1, 4), ("ect_data", "unseen_pos", 7, 8),
                    ("ect_data", "swap", 4, 4), ("ect_data_companion", "swap", 2, 5),
                    ("constructed_ect_data", "id", 3, 3)])
    pools = {"constructed_ect_data": {"n_original_demos": 64, "n_counterpart_demos": 180, "n_examples": 30000,
                                      "updates": 100, "epochs": 0.1067}}
    df = layout_table(rec, pools)
    u = df[df.block == "ur5e"].set_index(["row", "cell"])
    r = u.loc[("Standard", "id")]
    p, lo, hi = wilson(9, 10)
    assert (r.k, r.n) == (9, 10) and r.lo == pytest.approx(lo, abs=1e-4) and r.hi == pytest.approx(hi, abs=1e-4)
    assert (u.loc[("Standard", "swap")].k, u.loc[("Standard", "swap")].n) == (1, 4)
    sw = u.loc[("ECT data", "swap")]                 # the companion, not the model's own 4/4
    assert sw.model == "ect_data_companion" and sw.companion and (sw.k, sw.n) == (2, 5)
    assert u.loc[("ECT data", "unseen_pos")].k == 7
    assert u.loc[("ECT data + ECT loss", "id")].n == 0          # no records: empty entry
    c = df[df.block == "calvin"].set_index(["row", "cell"])
    assert c.loc[("Standard", "unseen_pos")].model == "ect_data" and c.loc[("Standard", "unseen_pos")].k == 7
    assert c.loc[("ECT data", "id")].epochs == pytest.approx(0.1067) and c.loc[("ECT data", "id")].k == 3
    md = layout_table_markdown(df)
    assert "9/10 [60, 98]" in md and "2/5 [12, 77]†" in md and "64 + 180" in md
    assert "2/5$^\\dagger$" in layout_table_latex(df)
    with pytest.raises(ValueError, match="lack columns"):
        layout_table(rec.drop(columns="cell"))


# ----------------------------------------------------------------------------- config + workflow
def test_config_block_validates_and_sizes():
    from pathlib import Path

    from ectlab.config import ConfigError, load_config, validate_config
    repo = Path(__file__).resolve().parents[1]
    d = load_config(repo / "config" / "config.yaml")["layout_study"]
    assert d == validate_config({})["layout_study"] and d["budget"] == 64 and d["seeds"] == [0]
    assert load_config(repo / "config" / "smoke.yaml")["layout_study"]["budget"] == 16
    assert load_config(repo / "config" / "paper.yaml")["layout_study"]["budget"] == 400
    with pytest.raises(ConfigError, match="layout_study.budget"):
        validate_config({"layout_study": {"budget": 40}})
    with pytest.raises(ConfigError, match="layout_study.episodes"):
        validate_config({"layout_study": {"episodes": {"unseen": 3}}})


def _dry_run(*args):
    import os
    import re
    import subprocess
    import sys
    from pathlib import Path
    repo = Path(__file__).resolve().parents[1]
    exe = Path(sys.executable).with_name("snakemake")
    env = dict(os.environ, PYTHONPATH=str(repo))
    res = subprocess.run([str(exe), "-n", "--forceall", *args], cwd=repo, env=env, capture_output=True, text=True,
                         timeout=300)
    out = res.stdout + res.stderr
    assert res.returncode == 0, out
    counts = {}
    for line in out.split("Job stats:", 1)[1].splitlines()[3:]:
        m = re.fullmatch(r"(\S+)\s+(\d+)", line.strip())
        if not m:
            break
        counts[m.group(1)] = int(m.group(2))
    return counts


def test_dry_run_layout_study_target(tmp_path):
    c = _dry_run("layout_study", "--configfile", "config/smoke.yaml")
    assert c["layout_demos"] == c["layout_counterparts"] == 16
    assert c["layout_train"] == c["layout_evaluate"] == 8 and c["layout_episodes"] == 6
    assert c["layout_natural_pairs"] == 2 and c["layout_table"] == c["layout_study"] == c["layout_probe_table"] == 1
    (tmp_path / "c.yaml").write_text("layout_study:\n  companions: false\n  calvin: false\n  seeds: [0, 1]\n")
    c = _dry_run("layout_study", "--configfile", "config/smoke.yaml", str(tmp_path / "c.yaml"))
    assert c["layout_train"] == 8 and "layout_counterparts" not in c and c["layout_natural_pairs"] == 1
    # `all` plans the study's jobs too, unless layout_study.in_all is false
    in_all = _dry_run("all", "--configfile", "config/smoke.yaml", str(tmp_path / "c.yaml"))
    jobs = {k: v for k, v in c.items() if k.startswith("layout_") and k != "layout_study"}   # not the target
    assert {k: v for k, v in in_all.items() if k.startswith("layout_")} == jobs
    (tmp_path / "off.yaml").write_text("layout_study:\n  in_all: false\n")
    off = _dry_run("all", "--configfile", "config/smoke.yaml", str(tmp_path / "off.yaml"))
    assert not any(k.startswith("layout") for k in off)


# ----------------------------------------------------------------------------- offline layout probe
def _probe_dataset(demo_files):
    from ectlab.training.dataset import DemoDataset
    rng = np.random.default_rng(0)
    emb = {f"pick up the {o} and put it in the basket": rng.normal(size=384).astype(np.float32)
           for o in ("can", "cube")}
    files = sorted(demo_files.values())
    return DemoDataset(files, [["demo_0"]] * len(files), horizon=4, embeddings=emb), files


class _FakePolicy:
    """Returns an expert chunk at the batch row's own time step, of the demo its agent view
    comes from (``by_view``: a policy that chooses its branch from the scene) or of its own
    demo (otherwise: one that reads its branch from anything but the agent view)."""

    def __init__(self, ds, by_view):
        from types import SimpleNamespace
        from ectlab.policy.config import CAMERA_KEYS
        self.cfg = SimpleNamespace(horizon=4, action_dim=7)
        self.ds, self.by_view, self.cams = ds, by_view, CAMERA_KEYS
        b = ds.get_batch(np.arange(len(ds)))
        self.chunks = b["actions"]
        # every object is on the table in every task: the instruction is part of each key
        self.row_of = {self._key(b[CAMERA_KEYS[1]][r], b["proprio"][r], b["lang_emb"][r]): r for r in range(len(ds))}
        self.demo_of = {self._key(b[CAMERA_KEYS[0]][r], b["lang_emb"][r]): int(ds.example_demo[r])
                        for r in range(len(ds))}
        assert len(self.row_of) == len(ds)

    @staticmethod
    def _key(*xs):
        return tuple(x.numpy().tobytes() for x in xs)

    def sample_actions(self, batch, noise):
        out = []
        for view, wrist, prop, lang in zip(batch[self.cams[0]], batch[self.cams[1]], batch["proprio"],
                                          batch["lang_emb"]):
            row = self.row_of[self._key(wrist, prop, lang)]
            if self.by_view:
                row = self.ds.example_index(self.demo_of[self._key(view, lang)], int(self.ds.example_t[row]))
            out.append(self.chunks[row])
        return torch.stack(out)


def test_layout_probe_tells_a_view_reader_from_a_shortcut(demo_files):
    from ectlab.layout_study.probe import _view_partner, demo_layouts, layout_probe
    ds, files = _probe_dataset(demo_files)
    lay_of = demo_layouts(files)
    layouts = [lay_of[d.file] for d in ds.demos]
    assert sorted(set(layouts)) == sorted(F.LAYOUT_NAMES)
    view = layout_probe(_FakePolicy(ds, True), ds, layouts)
    short = layout_probe(_FakePolicy(ds, False), ds, layouts)
    assert list(view.t) == [0, 16, 40] and (view.n == 8).all() and np.allclose(view.chance, 0.25)
    assert (view.own_layout == 1.0).all() and (view.follows_view == 1.0).all()
    assert (short.own_layout == 1.0).all() and (short.follows_view == 0.0).all()
    # the view partner is always another layout, of the same rank
    lay = ["a", "a", "b", "b", "c"]
    assert [lay[j] for j in _view_partner(lay)] == ["b", "b", "c", "c", "a"]
    with pytest.raises(ValueError, match="layout names"):
        layout_probe(_FakePolicy(ds, True), ds, layouts[:-1])
