"""The position-generalization family (ectlab.eval.posgen, issue 38 item 3): displaced
scenes, pairing with the id cell, validity and the Spatial referent, determinism, the
halving distance, the table, the expert on displaced episodes, the evaluation helper and
the workflow's rules."""
from __future__ import annotations

import math
import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from ectlab.eval import posgen as P
from ectlab.eval.cells import SPATIAL_MARGIN, base_scene, invalid_reason, make_episodes, referent_goals, with_pos
from ectlab.tasks.suites import get_task

REPO = Path(__file__).resolve().parents[1]


def _positions(scene):
    return {x.name: (tuple(x.pos), x.yaw) for x in (*scene.fixtures, *scene.objects)}


def _check_only_moved(spec, target, d, n=4, seed=0):
    item = P.named_item(spec, target)[0]
    for i in range(n):
        scene, info = P.posgen_scene(spec, target, d, seed, i)
        base = base_scene(spec, seed, i, info["retry"])
        a, b = _positions(base), _positions(scene)
        assert set(a) == set(b)
        moved = [k for k in a if a[k] != b[k]]
        assert moved == ([item] if d else []), (spec.name, target, d, i, moved)
        dist = math.hypot(*np.subtract(b[item][0], a[item][0])) * 100
        assert dist == pytest.approx(d, abs=1e-6) and info["achieved_cm"] == pytest.approx(d, abs=1e-3)
        assert b[item][1] == a[item][1]                       # heading kept
        assert info["moved"] == item and not info["fallback"]
        if d:
            assert invalid_reason(scene, spec.goals) is None


@pytest.mark.parametrize("suite, task", [("spatial", "spatial_00"), ("spatial", "spatial_01"), ("goal", "goal_01"),
                                         ("goal", "goal_06")])
@pytest.mark.parametrize("d", [2, 8, 16])
def test_object_family_moves_the_named_object_by_d_and_nothing_else(suite, task, d):
    spec = get_task(suite, task)
    assert P.named_item(spec, "object")[0] == spec.goals[0][1]
    _check_only_moved(spec, "object", d)


@pytest.mark.parametrize("suite, task, fixture", [("goal", "goal_01", "plate"), ("goal", "goal_03", "basket"),
                                                  ("spatial", "spatial_00", "plate")])
def test_place_family_moves_only_the_destination_fixture(suite, task, fixture):
    spec = get_task(suite, task)
    assert P.named_item(spec, "place")[0] == fixture
    for d in (4, 12):
        _check_only_moved(spec, "place", d)


def test_families_that_do_not_apply_are_named_not_invented():
    assert P.named_item(get_task("goal", "goal_00"), "object") == (None, "no movable named object (the goal opens "
                                                                      "a fixture)")
    assert "table region" in P.named_item(get_task("goal", "goal_06"), "place")[1]
    assert P.named_item(get_task("goal", "goal_06"), "object")[0] == "cube"
    assert P.applicable_tasks("goal", ["goal_00", "goal_01", "goal_06"], "object") == ["goal_01", "goal_06"]
    assert P.applicable_tasks("goal", ["goal_00", "goal_01", "goal_06"], "place") == ["goal_01"]
    with pytest.raises(ValueError, match="does not apply"):
        P.posgen_scene(get_task("goal", "goal_00"), "object", 8, 0, 0)


@pytest.mark.parametrize("suite, task", [("spatial", "spatial_00"), ("goal", "goal_01")])
def test_d0_is_the_id_cell(suite, task):
    pg = P.make_posgen_episodes(suite, task, "object", [0], 3, 0, image_size=32)
    idc = make_episodes(suite, task, "id", 3, 0, image_size=32)
    for a, b in zip(pg, idc):
        assert a.scene_json == b.scene_json and np.array_equal(a.init_state, b.init_state)
        assert a.instruction == b.instruction and a.goals == b.goals and a.episode == b.episode
        assert a.cell == "posgen_object_0" and a.info["achieved_cm"] == 0 and not a.counterfactual


def test_spatial_rejects_displacements_that_change_the_referent():
    spec = get_task("spatial", "spatial_00")           # "the black bowl next to the plate"
    base = base_scene(spec, 0, 0)
    a, b = base.object("bowl_a").pos, base.object("bowl_b").pos
    flipped = with_pos(base, {"bowl_a": b, "bowl_b": a})
    assert referent_goals(spec, flipped)[0][0][1] == "bowl_b"
    assert "now picks bowl_b" in P.displacement_problem(spec, flipped)
    # at 16 cm some first directions flip (or blur) the relation; those are redrawn
    rejected = 0
    for i in range(20):
        rng = np.random.default_rng(P.derive_seed(0, "posgen", "spatial", spec.name, "object", i))
        theta = rng.uniform(0, 2 * math.pi)
        base = base_scene(spec, 0, i)
        p = np.add(base.object("bowl_a").pos, 0.16 * np.array([math.cos(theta), math.sin(theta)]))
        why = P.displacement_problem(spec, with_pos(base, {"bowl_a": tuple(p)}))
        rejected += bool(why and ("picks" in why or "ambiguous" in why))
        scene, info = P.posgen_scene(spec, "object", 16, 0, i)
        goals, margin = referent_goals(spec, scene)
        assert goals[0][1] == "bowl_a" and margin >= SPATIAL_MARGIN
    assert rejected >= 1
    for target in ("object", "place"):                   # the place family keeps the referent too
        for i in range(6):
            scene, _ = P.posgen_scene(get_task("spatial", "spatial_01"), target, 12, 0, i)
            goals, margin = referent_goals(get_task("spatial", "spatial_01"), scene)
            assert goals[0][1] == "bowl_a" and margin >= SPATIAL_MARGIN


def test_invalid_displacements_are_redrawn_and_the_last_resort_is_recorded(monkeypatch):
    spec = get_task("goal", "goal_03")
    redrawn = 0
    for i in range(12):
        scene, info = P.posgen_scene(spec, "object", 16, 0, i)
        assert invalid_reason(scene, spec.goals) is None
        if info["direction_tries"] > 1:
            rng = np.random.default_rng(P.derive_seed(0, "posgen", "goal", spec.name, "object", i))
            theta = rng.uniform(0, 2 * math.pi)
            base = base_scene(spec, 0, i)
            p = np.add(base.object("cube").pos, 0.16 * np.array([math.cos(theta), math.sin(theta)]))
            assert P.displacement_problem(spec, with_pos(base, {"cube": tuple(p)})) is not None
            redrawn += 1
    assert redrawn >= 1
    monkeypatch.setattr(P, "displace", lambda *a, **k: None)   # no direction ever valid: the fallback
    scene, info = P.posgen_scene(spec, "object", 80, 0, 0)     # 80 cm leaves the workspace every way
    assert info["fallback"] and 0 < info["achieved_cm"] < 80 and info["retry"] == 0
    assert invalid_reason(scene, spec.goals) is None


def test_same_seed_same_episodes():
    a = P.make_posgen_suite("goal", "object", ["goal_00", "goal_01"], [0, 8], 2, 3, image_size=32)
    b = P.make_posgen_suite("goal", "object", ["goal_00", "goal_01"], [0, 8], 2, 3, image_size=32)
    c = P.make_posgen_suite("goal", "object", ["goal_00", "goal_01"], [0, 8], 2, 4, image_size=32)
    assert len(a) == 4 and {e.task for e in a} == {"goal_01"} and a == b
    assert [e.scene_json for e in a] != [e.scene_json for e in c]
    assert [e.cell for e in a] == ["posgen_object_0"] * 2 + ["posgen_object_8"] * 2
    assert P.parse_cell("posgen_object_8") == ("object", 8.0) and P.parse_cell("swap") is None


def test_half_distance_by_hand():
    D = [0, 2, 4, 8, 12, 16]
    assert P.half_distance(D, [0.8, 0.8, 0.6, 0.2, 0.0, 0.0]) == (pytest.approx(4 + 0.2 / 0.4 * 4), "")   # 6.0
    assert P.half_distance(D, [1.0, 0.5, 0.4, 0.1, 0, 0])[0] == pytest.approx(2.0)       # exactly half at 2
    assert P.half_distance(D, [0.6, 0.7, 0.2, 0.1, 0, 0])[0] == pytest.approx(2 + 0.4 / 0.5 * 2)   # 3.6
    h, note = P.half_distance(D, [0.8, 0.8, 0.7, 0.6, 0.5, 0.45])
    assert math.isnan(h) and note == "not reached"
    h, note = P.half_distance(D, [0.0, 0.1, 0, 0, 0, 0])
    assert math.isnan(h) and note.startswith("undefined")


def _records(tmp_path):
    rows = []
    rates = {0: {0: 4, 8: 2, 16: 0}, 1: {0: 3, 8: 3, 16: 1}}    # successes of 4 per (seed, d)
    for seed, by_d in rates.items():
        for d, k in by_d.items():
            for j in range(4):
                rows.append({"arch": "prefix", "method": "standard", "scale": 100, "seed": seed, "suite": "goal",
                             "task": "goal_06", "cell": P.cell_name("object", d), "episode": j,
                             "success": j < k})
    p = tmp_path / "r.parquet"
    pd.DataFrame(rows).to_parquet(p)
    return p


def test_position_curve_table_and_figure(tmp_path):
    t = P.position_curve_table([_records(tmp_path)], trained_tasks={"goal": ["goal_00", "goal_06"]})
    m = t[t.status == "measured"].set_index("distance_cm")
    assert list(m.k) == [7, 5, 1] and list(m.n) == [8, 8, 8]
    assert m.loc[8.0, "per_seed"] == "0:0.500 1:0.750"
    assert m.loc[0.0, "lo"] < m.loc[0.0, "success"] == 0.875 < m.loc[0.0, "hi"]
    # pooled 0.875, 0.625, 0.125: half 0.4375 between 8 and 16 -> 8 + (0.625 - 0.4375) / 0.5 * 8 = 11.0
    assert m.loc[0.0, "half_distance_cm"] == pytest.approx(11.0)
    # seed 0: 1, .5, 0 -> 8.0; seed 1: .75, .75, .25 -> 8 + (.75 - .375) / .5 * 8 = 14.0
    assert m.loc[0.0, "half_distance_per_seed"] == "0:8.00 1:14.00"
    assert "goal_00: no movable named object" in m.loc[0.0, "not_applicable"]
    na = t[t.status == "not applicable"]
    assert list(na.target) == ["place"]                 # no task with a place fixture: listed, not invented
    assert "goal_06: the target is a table region" in na.not_applicable.iloc[0] and math.isnan(na.k.iloc[0])
    png = P.position_curve_figure(t, tmp_path / "f.png")
    assert png.stat().st_size > 1000


def test_the_expert_solves_displaced_episodes_at_8cm():
    from ectlab.eval.oracle import run_oracle
    for suite, task in (("spatial", "spatial_00"), ("goal", "goal_01")):
        for target in ("object", "place"):
            eps = P.make_posgen_episodes(suite, task, target, [8], 3, 0, image_size=32)
            ok = [bool(run_oracle(e)["success"]) for e in eps]
            assert sum(ok) >= 2, (suite, task, target, ok)


def test_evaluate_model_on_a_model_directory(tmp_path):
    """The helper another engineer uses on a model trained outside the grid."""
    import torch

    from ectlab.policy import make_policy
    from ectlab.training import debug_config
    cfg = debug_config()
    torch.manual_seed(0)
    policy = make_policy(cfg.policy)
    d = tmp_path / "my_model"
    d.mkdir()
    torch.save({"format": "ectlab.policy/1", "model": policy.state_dict(), "ema": None,
                "policy_config": cfg.policy.to_dict()}, d / "policy.pt")
    eps = P.make_posgen_episodes("goal", "goal_01", "place", [0, 8], 1, 0, image_size=32)
    from ectlab.eval.cells import save_episodes
    ep_file = save_episodes(tmp_path / "posgen_place.hdf5", eps)
    emb = tmp_path / "emb.npz"
    np.savez(emb, texts=np.array([eps[0].instruction]), embeddings=np.zeros((1, 384), np.float32),
             model=np.array("test"))
    out = P.evaluate_model(d, [ep_file], tmp_path / "rec.parquet", embeddings=str(emb), config=None,
                           horizon=4, n_envs=2)
    assert out["episodes"] == 2
    t = P.position_curve_table([tmp_path / "rec.parquet"], [ep_file])
    assert list(t.distance_cm) == [0.0, 8.0] and list(t.method) == ["my_model"] * 2
    assert list(t.achieved_cm) == [0.0, 8.0]


def test_workflow_dry_run_plans_the_posgen_rules(tmp_path):
    from conftest import require_snakemake
    exe = require_snakemake()                # skipped without snakemake; a failure under CI
    for item in ("Snakefile", "workflow", "config"):
        (shutil.copytree if (REPO / item).is_dir() else shutil.copy)(REPO / item, tmp_path / item)
    env = dict(os.environ)
    env.pop("MUJOCO_GL", None)
    res = subprocess.run([exe, "-n", "posgen", "--configfile", "config/smoke.yaml"], cwd=tmp_path, env=env,
                         capture_output=True, text=True, timeout=300)
    out = res.stdout + res.stderr
    assert res.returncode == 0, out
    counts = {}
    for line in out.split("Job stats:", 1)[1].splitlines()[3:]:
        parts = line.split()
        if len(parts) != 2 or not parts[1].isdigit():
            break
        counts[parts[0]] = int(parts[1])
    # smoke: one task per suite; both families apply to spatial_00, object_00 and long_00, neither
    # to goal_00 (it opens the drawer), so goal has no file and no job; 3 prefix models at 100%
    assert counts["posgen_episodes"] == 3 + 3
    assert counts["posgen_eval"] == 3 * 3
    assert counts["posgen_table"] == counts["posgen"] == 1
    assert "results/tables/position_curve.csv" in out and "results/figures/position_curve.png" in out
