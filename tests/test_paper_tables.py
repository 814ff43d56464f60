"""Paper tables and figures (ectlab.report: tables, swap_coverage, figures) on small
hand-built record sets whose values are checked against hand computation and statsmodels."""
from __future__ import annotations

import hashlib
import json
import math

import h5py
import numpy as np
import pandas as pd
import pytest
from statsmodels.stats.proportion import confint_proportions_2indep, proportion_confint

from ectlab.report import figures as F
from ectlab.report import formatting as Fmt
from ectlab.report import records as R
from ectlab.report import swap_coverage as S
from ectlab.report import tables as T
from ectlab.config import validate_config
from ectlab.seeding import derive_seed
from ectlab.stats import hierarchical_bootstrap_diff
from ectlab.report.table_writers import to_latex

TRAJ = [[0.0, 0.0, 0.2, 0.04], [0.05, 0.02, 0.15, 0.04], [0.1, 0.05, 0.1, 0.0]]


def episodes(arch, method, scale, seed, suite, cell, k, n, task=None, rule=None, source_k=0, start=0):
    """n records of one model / seed / cell, the first k successful (and the first
    source_k with the source task completed)."""
    task = task or f"{suite}_00"
    return [dict(arch=arch, method=method, scale=scale, seed=seed, suite=suite, task=task, cell=cell,
                 counterfactual=cell in ("swap", "task"), episode=start + i, rule=rule, success=i < k,
                 source_success=i < source_k, goals=json.dumps([["on", "bowl", "plate"]]),
                 traj=[[x + 0.01 * i for x in p[:2]] + p[2:] for p in TRAJ])
            for i in range(n)]


def frame(*groups) -> pd.DataFrame:
    return pd.DataFrame([r for g in groups for r in g])


# Counts (successes of 10 per seed) of a small grid: prefix x {standard, ect_data, ect_loss}
# with seeds 0 and 1, prefix standard at 50%, cross standard (seed 0).
COUNTS = {
    ("prefix", "standard", 100): {"id": (9, 8), "swap": (3, 5), "task": (2, 2)},
    ("prefix", "ect_data", 100): {"id": (9, 9), "swap": (6, 8), "task": (3, 4)},
    ("prefix", "ect_loss", 100): {"id": (10, 9), "swap": (7, 9), "task": (3, 3)},
    ("prefix", "standard", 50): {"id": (7,), "swap": (2,), "task": (1,)},
    ("cross", "standard", 100): {"id": (6,), "swap": (1,), "task": (0,)},
}


def grid_records(counts=COUNTS, suites=("spatial",), n=10) -> pd.DataFrame:
    rows = []
    for (arch, method, scale), cells in counts.items():
        for suite in suites:
            for cell, ks in cells.items():
                for seed, k in zip((0, 1), ks):
                    rows += episodes(arch, method, scale, seed, suite, cell, k, n,
                                     rule=("R_x" if cell == "task" else None), source_k=n - k)
    return pd.DataFrame(rows)


@pytest.fixture(scope="module")
def records():
    return grid_records()


def row(df, **kw):
    m = np.ones(len(df), dtype=bool)
    for k, v in kw.items():
        m &= (df[k] == v).to_numpy()
    assert m.sum() == 1, (kw, m.sum())
    return df[m].iloc[0]


# ----------------------------------------------------------------------------- five cell
def test_five_cell_hand_values(records):
    t = T.five_cell(records)
    r = row(t, suite="spatial", arch="prefix", method="standard", scale=100, cell="swap")
    assert (r.n_seeds, r.k, r.n) == (2, 8, 20)
    assert r.rate == pytest.approx(0.4)
    assert r.sd == pytest.approx(round(np.std([0.3, 0.5], ddof=1), 4))
    lo, hi = proportion_confint(8, 20, method="wilson")
    assert (r.lo, r.hi) == (round(lo, 4), round(hi, 4))
    assert bool(r.counterfactual) and not bool(row(t, method="standard", scale=100, arch="prefix", cell="id")
                                                .counterfactual)
    one = row(t, arch="cross", method="standard", cell="id")
    assert one.n_seeds == 1 and math.isnan(one.sd) and one.rate == pytest.approx(0.6)
    # stable paper order: prefix before cross, standard before ECT, 100% before 50%, cells in CELLS order
    models = list(dict.fromkeys(zip(t.arch, t.method, t.scale)))
    assert models == [("prefix", "standard", 100), ("prefix", "standard", 50), ("prefix", "ect_data", 100),
                      ("prefix", "ect_loss", 100), ("cross", "standard", 100)]
    assert list(t[(t.arch == "prefix") & (t.method == "standard") & (t.scale == 100)].cell) == ["id", "swap", "task"]
    d = T.five_cell_display(t)
    assert len(d) == 5 and list(d.columns[-3:]) == ["ID", "Swap", "Task"]
    assert d.iloc[0]["Swap"] == f"40.0 ± 14.1 [{100 * lo:.1f}, {100 * hi:.1f}]"


def test_counterfactual_main_gain_and_newcombe(records):
    t = T.counterfactual_main(records)
    assert set(t.cell) == {"swap", "task"} and set(t.scale) == {100}
    r = row(t, arch="prefix", method="ect_data", cell="swap")
    assert r.rate == pytest.approx(0.7) and r.ref_rate == pytest.approx(0.4) and r.gain == pytest.approx(0.3)
    lo, hi = confint_proportions_2indep(14, 20, 8, 20, method="newcomb", compare="diff")
    assert (r.lo, r.hi) == (round(lo, 4), round(hi, 4))
    std = row(t, arch="prefix", method="standard", cell="swap")
    assert math.isnan(std.gain)
    # the cross standard model is its own reference: no gain
    assert math.isnan(row(t, arch="cross", method="standard", cell="task").gain)
    # the display's Delta interval is the seed-level bootstrap; Newcombe stays in the CSV only
    d = T.counterfactual_main_display(t)
    assert d.iloc[1]["Δ Swap [seed CI]"] == f"+30.0 [{Fmt.fmt_signed(r.boot_lo)}, {Fmt.fmt_signed(r.boot_hi)}]"
    assert not any("Newcombe" in c for c in d.columns)


def test_counterfactual_main_seed_bootstrap_per_seed_and_mcnemar(records):
    t = T.counterfactual_main(records, B=400, seed=3)
    r = row(t, arch="prefix", method="ect_data", cell="swap")
    sub = records[(records.scale == 100) & (records.arch == "prefix") & (records.cell == "swap")]
    ref = hierarchical_bootstrap_diff(sub[sub.method == "ect_data"], sub[sub.method == "standard"], B=400,
                                      seed=derive_seed(3, "counterfactual_main", "ect_data", "prefix", "spatial",
                                                       "swap"))
    assert (r.boot_lo, r.boot_hi) == (round(ref["lo"], 4), round(ref["hi"], 4)) and r.B == 400
    assert r.boot_lo <= r.gain <= r.boot_hi
    # seeds 0 / 1: ECT data 6/10, 8/10 vs Standard 3/10, 5/10
    assert (r.per_seed, r.ref_per_seed) == ("6/10, 8/10", "3/10, 5/10")
    # episodes 0..k-1 succeed: each seed has 3 episodes only ECT data solves, none only Standard
    assert (r.pairing, r.n_pairs, r.method_only, r.ref_only) == ("seed+episode", 20, 6, 0)
    assert r.mcnemar_p == pytest.approx(round(2 * 0.5 ** 6, 4))
    d = T.counterfactual_main_display(t)
    assert d.iloc[1]["Swap per seed"] == "6/10, 8/10" and d.iloc[1]["Swap wins/losses (McNemar p)"] == "6/0, p 0.031"
    assert d.iloc[0]["Swap wins/losses (McNemar p)"] == ""                       # Standard: no comparison
    pd.testing.assert_frame_equal(t, T.counterfactual_main(records, B=400, seed=3))
    assert not T.counterfactual_main(records, B=400, seed=4)[["boot_lo", "boot_hi"]].equals(t[["boot_lo", "boot_hi"]])


def test_counterfactual_pairs_by_seed_and_episode_only():
    # Standard solves episodes 0-3, ECT data 2-7 (seed 0): 4 wins (4-7), 2 losses (0, 1)
    rec = frame(episodes("prefix", "standard", 100, 0, "spatial", "swap", 4, 10),
                [dict(e, success=2 <= e["episode"] <= 7)
                 for e in episodes("prefix", "ect_data", 100, 0, "spatial", "swap", 0, 10)],
                episodes("prefix", "ect_data", 100, 1, "spatial", "swap", 9, 10))   # seed 1: no Standard
    r = row(T.counterfactual_main(rec, B=100), method="ect_data", cell="swap")
    assert (r.n_pairs, r.method_only, r.ref_only) == (10, 4, 2)
    assert r.mcnemar_p == pytest.approx(round(2 * (1 + 6 + 15) / 64, 4))
    assert r.gain == pytest.approx((0.6 + 0.9) / 2 - 0.4) and r.per_seed == "6/10, 9/10"
    # no shared training seed: no pairs, no test
    rec2 = frame(episodes("prefix", "standard", 100, 0, "spatial", "swap", 4, 10),
                 episodes("prefix", "ect_data", 100, 1, "spatial", "swap", 9, 10))
    r2 = row(T.counterfactual_main(rec2, B=100), method="ect_data", cell="swap")
    assert r2.pairing == "none" and r2.n_pairs == 0 and math.isnan(r2.mcnemar_p)
    assert r2.gain == pytest.approx(0.5)


def test_counterfactual_per_task_splits_the_suite_mean():
    # task 00: ECT data 8/10 vs Standard 2/10; task 01: both 1/10 -> the suite gain is all task 00's
    rec = frame(episodes("prefix", "standard", 100, 0, "spatial", "swap", 2, 10, task="spatial_00"),
                episodes("prefix", "standard", 100, 0, "spatial", "swap", 1, 10, task="spatial_01"),
                episodes("prefix", "ect_data", 100, 0, "spatial", "swap", 8, 10, task="spatial_00"),
                episodes("prefix", "ect_data", 100, 0, "spatial", "swap", 1, 10, task="spatial_01"))
    t = T.counterfactual_per_task(rec, B=200)
    a, b = row(t, task="spatial_00", method="ect_data"), row(t, task="spatial_01", method="ect_data")
    assert a.gain == pytest.approx(0.6) and (a.method_only, a.ref_only) == (6, 0)
    assert b.gain == pytest.approx(0.0) and (b.method_only, b.ref_only) == (0, 0) and b.mcnemar_p == 1.0
    assert b.boot_lo <= 0.0 <= b.boot_hi
    m = row(T.counterfactual_main(rec, B=200), method="ect_data")
    assert m.gain == pytest.approx(0.3) and m.per_seed == "9/20" and (m.method_only, m.ref_only) == (6, 0)
    d = T.counterfactual_per_task_display(t)
    assert list(d["Task id"]) == ["spatial_00", "spatial_00", "spatial_01", "spatial_01"]
    assert "Δ Swap [seed CI]" in d.columns


def test_decomposition_values_and_bootstrap_determinism(records):
    t = T.decomposition(records, B=300, seed=7)
    assert list(zip(t.arch, t.cell)) == [("prefix", "id"), ("prefix", "swap"), ("prefix", "task")]
    r = row(t, cell="swap")
    assert (r.standard, r.ect_data, r.ect_loss) == pytest.approx((0.4, 0.7, 0.8))
    assert r.delta_data == pytest.approx(0.3) and r.delta_loss == pytest.approx(0.1) and r.B == 300
    sub = records[(records.scale == 100) & (records.arch == "prefix") & (records.cell == "swap")]
    ref = hierarchical_bootstrap_diff(sub[sub.method == "ect_data"], sub[sub.method == "standard"], B=300,
                                      seed=derive_seed(7, "decomposition", "data", "prefix", "spatial", "swap"))
    assert (r.delta_data_lo, r.delta_data_hi) == (round(ref["lo"], 4), round(ref["hi"], 4))
    assert r.delta_data_lo <= r.delta_data <= r.delta_data_hi
    again = T.decomposition(records, B=300, seed=7)
    pd.testing.assert_frame_equal(t, again)
    other = T.decomposition(records, B=300, seed=8)
    assert not other[["delta_data_lo", "delta_data_hi"]].equals(t[["delta_data_lo", "delta_data_hi"]])
    # a row's interval does not depend on which other rows the table has
    alone = T.decomposition(records[records.cell == "swap"], B=300, seed=7)
    pd.testing.assert_frame_equal(alone.reset_index(drop=True), t[t.cell == "swap"].reset_index(drop=True))


def test_per_seed_columns_mean_sd(records):
    t = T.per_seed(records)
    assert [c for c in t.columns if c.startswith("seed_")] == ["seed_0", "seed_1"]
    r = row(t, arch="prefix", method="ect_loss", cell="swap")
    assert (r.seed_0, r.seed_1, r.n_seeds) == (0.7, 0.9, 2)
    assert r["mean"] == pytest.approx(0.8) and r.sd == pytest.approx(round(np.std([0.7, 0.9], ddof=1), 4))
    c = row(t, arch="cross", cell="id")
    assert c.seed_0 == 0.6 and math.isnan(c.seed_1)
    assert 50 not in set(t.scale)
    d = T.per_seed_display(t)
    assert {"Seed 0", "Seed 1", "Mean", "Std."} <= set(d.columns)


def test_key_deltas_newcombe_and_bootstrap(records):
    t = T.key_deltas(records, B=200, seed=3)
    assert set(t.cell) == {"id", "swap"} and set(t.method) == {"ect_data", "ect_loss"} and set(t.arch) == {"prefix"}
    r = row(t, method="ect_loss", cell="id")
    assert r["diff"] == pytest.approx(0.95 - 0.85)
    lo, hi = confint_proportions_2indep(19, 20, 17, 20, method="newcomb", compare="diff")
    assert (r.newcombe_lo, r.newcombe_hi) == (round(lo, 4), round(hi, 4))
    assert r.boot_lo <= r["diff"] <= r.boot_hi
    pd.testing.assert_frame_equal(t, T.key_deltas(records, B=200, seed=3))
    d = T.key_deltas_display(t)
    assert list(d.columns[:4]) == ["Arch", "Suite", "Comparison", "Δ Swap"] and len(d) == 2


def test_sweep_scales(records):
    t = T.sweep(records)
    assert set(t.method) == {"standard"}
    p = t[(t.arch == "prefix") & (t.cell == "swap")]
    assert list(p.scale) == [50, 100] and list(p.rate) == [0.2, 0.4]
    d = T.sweep_display(t)
    assert "Swap 50%" in d.columns and "Swap 100%" in d.columns
    assert d[d.Arch == "cross"].iloc[0]["Swap 50%"] == ""


def test_cross_arch_only_methods_with_both(records):
    t = T.cross_arch(records)
    assert set(t.method) == {"standard"} and len(t) == 3
    r = row(t, cell="id")
    assert (r.prefix, r.cross, r["diff"]) == pytest.approx((0.85, 0.6, 0.25))
    lo, hi = confint_proportions_2indep(17, 20, 6, 10, method="newcomb", compare="diff")
    assert (r.lo, r.hi) == (round(lo, 4), round(hi, 4))
    assert len(T.cross_arch(records[records.arch == "prefix"])) == 0


# ----------------------------------------------------------------------------- labels
def label_frame():
    rows = []
    for method, labs in (("standard", ["correct"] * 2 + ["source_retrieval"] * 5 + ["other_task_retrieval"] * 2
                          + ["collapse"]),
                         ("ect_loss", ["correct"] * 6 + ["source_retrieval"] * 3 + ["collapse"])):
        for i, lab in enumerate(labs):
            rows.append(dict(arch="prefix", method=method, scale=100, seed=i % 2, suite="goal", task="goal_00",
                             cell="task", episode=i // 2, success=lab == "correct", coarse_label=lab,
                             nn_is_source=lab == "source_retrieval", nn_task_euclid="goal_00"))
    return pd.DataFrame(rows)


def test_label_shares_wilson_and_partition():
    t = T.label_shares(label_frame())
    r = row(t, method="standard", label="source_retrieval")
    assert (r.k, r.n, r.share) == (5, 10, 0.5)
    lo, hi = proportion_confint(5, 10, method="wilson")
    assert (r.lo, r.hi) == (round(lo, 4), round(hi, 4))
    assert row(t, method="standard", label="retrieval_like").k == 7
    base = t[~t["aggregate"].astype(bool)]
    assert (base.groupby("method").share.sum() - 1).abs().max() < 1e-9
    assert list(t[t.method == "standard"].label) == list(Fmt.LABEL_ORDER)
    d = T.label_shares_display(t)
    assert d.iloc[0]["Source retr."].startswith("5/10 (50.0 [")


def test_source_completion_rules_and_nn():
    rec = frame(episodes("prefix", "standard", 100, 0, "goal", "task", 2, 6, rule="R_g1", source_k=4),
                episodes("prefix", "standard", 100, 0, "goal", "task", 0, 4, rule="R_g3", source_k=1, start=6),
                episodes("prefix", "standard", 100, 0, "goal", "id", 4, 4))
    lab = rec[list(R.EPISODE_KEYS)].copy()
    lab["nn_is_source"] = rec.episode < 5
    t = T.source_completion(rec, lab)
    assert list(t.rule) == ["R_g1", "R_g3", "all"] and set(t.cell) == {"task"}
    a = row(t, rule="all")
    assert (a.n, a.source_k, a.nn_source_k) == (10, 5, 5)
    assert row(t, rule="R_g1").nn_source_k == 5 and row(t, rule="R_g3").source_rate == 0.25
    lo, hi = proportion_confint(5, 10, method="wilson")
    assert (a.source_lo, a.source_hi) == (round(lo, 4), round(hi, 4))
    no_labels = T.source_completion(rec)
    assert no_labels.nn_source_rate.isna().all() and (no_labels.nn_n == 0).all()
    assert len(T.source_completion_display(t)) == 3


# ----------------------------------------------------------------------------- swap coverage
def test_layout_distance_and_swap_coverage():
    a = {"plate": [0.0, 0.0, 0.0], "bowl": [0.1, 0.0, 1.0]}
    b = {"plate": [0.0, 0.3, 0.0], "bowl": [0.1, 0.4, 0.0], "other": [9, 9, 9]}
    assert S.layout_distance(a, b) == pytest.approx(0.35)       # mean of 0.3 and 0.4; yaw ignored
    assert math.isnan(S.layout_distance(a, {"x": [0, 0]}))
    L = lambda y: {"plate": [0.0, 0.0, 0.0], "bowl": [0.0, y, 0.0]}  # noqa: E731
    orig = pd.DataFrame({"suite": "spatial", "task": "t0", "layout": [L(0.0), L(0.1)]})
    trans = pd.DataFrame({"suite": "spatial", "task": "t0", "layout": [L(-0.2)]})
    swap = pd.DataFrame({"suite": "spatial", "task": "t0", "episode": [0, 1], "layout": [L(-0.1), L(0.3)]})
    ident = pd.DataFrame({"suite": "spatial", "task": "t0", "episode": [0, 1], "layout": [L(0.02), L(0.1)]})
    d = S.swap_distances(swap, orig, trans, ident)
    sw = d[d.cell == "swap"]
    assert list(sw.to_original) == pytest.approx([0.05, 0.1]) and list(sw.to_transformed) == pytest.approx([0.05, 0.25])
    s = S.swap_coverage(d).iloc[0]
    assert s.id_scale_cm == pytest.approx(100 * np.percentile([0.01, 0.0], 90))
    assert s.median_to_original_cm == pytest.approx(7.5) and s.min_to_transformed_cm == pytest.approx(5.0)
    assert s.within_id_scale_transformed == 0.0 and s.n_swap == 2


def _bowls(a, b, plate=(0.1, 0.0)):
    """A Spatial-like layout: two identical bowls at ``a`` and ``b`` and a plate."""
    return {"bowl_a": [a[0], a[1], 0.0], "bowl_b": [b[0], b[1], 0.0], "plate": [plate[0], plate[1], 0.0]}


BOWL_LOOKS = {"bowl_a": "object:bowl:white:1:none", "bowl_b": "object:bowl:white:1:none",
              "plate": "fixture:plate:default"}


def test_identical_bowls_swapped_are_at_distance_zero_under_permutation_matching():
    train = _bowls((0.0, 0.1), (0.0, -0.1))
    swapped = _bowls((0.0, -0.1), (0.0, 0.1))           # the two bowls exchanged
    # by name each bowl moved 0.2 m, the plate 0: mean 0.4 / 3
    assert S.layout_distance(swapped, train) == pytest.approx(0.4 / 3)
    assert S.match_layouts(swapped, train, BOWL_LOOKS) == (pytest.approx(0.0), True)
    # bowls that look different are matched by name, even with looks
    looks = dict(BOWL_LOOKS, bowl_b="object:bowl:red:1:none")
    assert S.match_layouts(swapped, train, looks) == (pytest.approx(0.4 / 3), False)
    # a near-swap: bowls 1 cm off their exchanged places -> the best permutation, 2 cm / 3
    near = _bowls((0.0, -0.09), (0.0, 0.09))
    d, perm = S.match_layouts(near, train, BOWL_LOOKS)
    assert d == pytest.approx(0.02 / 3) and perm
    # the exchanged entities alone: only the two bowls enter the mean
    assert S.layout_distance(near, train, BOWL_LOOKS, only=["bowl_a", "bowl_b"]) == pytest.approx(0.01)
    assert S.layout_distance(near, train, only=["bowl_a", "bowl_b"]) == pytest.approx(0.19)
    # the look keys come from the stored scene: same type and default look -> same key
    scene = json.dumps({"fixtures": [{"name": "plate", "type": "plate", "pos": [0.1, 0], "yaw": 0, "color": None}],
                        "objects": [{"name": n, "type": "bowl", "pos": [0, 0], "yaw": 0, "appearance": None}
                                    for n in ("bowl_a", "bowl_b")], "environment": {}})
    lk = S.entity_looks(scene)
    assert lk["bowl_a"] == lk["bowl_b"] != lk["plate"]


def test_nearest_counterpart_per_construction_and_episode_table():
    train = _bowls((0.0, 0.1), (0.0, -0.1))
    orig = pd.DataFrame({"suite": "spatial", "task": "t0", "layout": [train], "looks": [BOWL_LOOKS]})
    # two constructions, names read from the data: "flip" puts the bowls 3 cm off the Swap state's
    # bowl places but each where the *other* bowl is, "shift" 6 cm off by name (plate moved 0.1 m in both)
    trans = pd.DataFrame({"suite": "spatial", "task": "t0", "looks": [BOWL_LOOKS] * 3,
                          "transform": ["shift", "flip", "flip"],
                          "layout": [_bowls((0.06, -0.1), (0.06, 0.1), plate=(0.2, 0.0)),
                                     _bowls((0.03, 0.1), (0.03, -0.1), plate=(0.2, 0.0)),
                                     _bowls((0.3, 0.3), (0.3, -0.3), plate=(0.2, 0.0))]})
    swap = pd.DataFrame({"suite": "spatial", "task": "t0", "episode": [0], "looks": [BOWL_LOOKS],
                         "swapped": [["bowl_a", "bowl_b"]], "layout": [_bowls((0.0, -0.1), (0.0, 0.1))]})
    d = S.swap_distances(swap, orig, trans)
    r = d.iloc[0]
    assert [c for c in d.columns if c.startswith("cp_")] == ["cp_flip", "cp_shift"]
    assert r.cp_flip == pytest.approx((0.03 + 0.03 + 0.1) / 3) and r.cp_shift == pytest.approx((0.06 + 0.06 + 0.1) / 3)
    assert r.to_transformed == pytest.approx(r.cp_flip) and r.to_original == pytest.approx(0.0)
    assert bool(r.permuted) is True                                   # flip is nearest with the bowls exchanged
    assert r.exchanged == "bowl_a+bowl_b" and r.exchanged_to_transformed == pytest.approx(0.03)
    assert r.by_name_to_original == pytest.approx(0.4 / 3)            # by name the swap looks far
    assert r.by_name_to_transformed == pytest.approx(r.cp_shift)      # and by name shift is nearest
    by_name = S.swap_distances(swap, orig, trans, matching="name").iloc[0]
    assert by_name.to_original == pytest.approx(0.4 / 3)
    # success of every model on the episode, over its seeds
    rec = frame(episodes("prefix", "ect_data", 100, 0, "spatial", "swap", 1, 1, task="t0"),
                episodes("prefix", "ect_data", 100, 1, "spatial", "swap", 0, 1, task="t0"),
                episodes("prefix", "standard", 100, 0, "spatial", "swap", 0, 1, task="t0"))
    per = S.swap_coverage_episodes(d, rec)
    p = per.iloc[0]
    assert (p.k_prefix_ect_data_100, p.n_prefix_ect_data_100, p.k_prefix_standard_100) == (1, 2, 0)
    disp = S.swap_coverage_episodes_display(per)
    assert disp.iloc[0]["prefix ECT data"] == "1/2" and disp.iloc[0]["To flip (cm)"] == "5.3"
    s = S.swap_coverage(d).iloc[0]
    assert s.median_to_original_cm == pytest.approx(0.0) and s.permuted_share == 1.0
    assert s.median_to_transformed_cm == pytest.approx(round(100 * 0.16 / 3, 4))
    assert s.median_by_name_to_transformed_cm == pytest.approx(round(100 * 0.22 / 3, 4))
    assert s.median_exchanged_to_transformed_cm == pytest.approx(3.0)


def _write_layout_files(root):
    """A demo file, a counterpart file and ID / Swap episode files in the workflow's layouts."""
    def scene(y):
        return json.dumps({"fixtures": [{"name": "plate", "type": "plate", "pos": [0.1, 0.0], "yaw": 0.0}],
                           "objects": [{"name": "bowl", "type": "bowl", "pos": [0.0, y], "yaw": 0.0}],
                           "environment": {}})
    demo, cp = root / "spatial_00.hdf5", root / "cp_spatial_00.hdf5"
    with h5py.File(demo, "w") as f:
        f.attrs.update(suite="spatial", task="spatial_00", goals=json.dumps([["on", "bowl", "plate"]]))
        for i in range(3):
            g = f.create_group(f"data/demo_{i}")
            g.attrs["layout"] = json.dumps({"plate": [0.1, 0.0, 0.0], "bowl": [0.0, 0.1 + 0.01 * i, 0.0]})
            t = np.linspace(0, 1, 12)[:, None]
            g.create_dataset("obs/ee_pos", data=np.hstack([0.1 * t, 0.1 * t + 0.01 * i, 0.2 - 0.1 * t]))
    with h5py.File(cp, "w") as f:
        f.attrs.update(suite="spatial", task="spatial_00", source_file=demo.name)
        for i in range(3):
            g = f.create_group(f"data/demo_{i}")
            g.attrs.update(source_demo=f"demo_{i}",
                           layout=json.dumps({"plate": [0.1, 0.0, 0.0], "bowl": [0.0, -0.1 - 0.01 * i, 0.0]}))
    eps = []
    for cell, y in (("id", 0.1), ("swap", -0.2)):
        p = root / f"{cell}.hdf5"
        with h5py.File(p, "w") as f:
            f.attrs["kind"] = "ectlab_eval_episodes"
            for e in range(2):
                g = f.create_group(f"episodes/ep_{e:06d}")
                g.attrs.update(suite="spatial", task="spatial_00", cell=cell, episode=e, scene=scene(y + 0.01 * e))
        eps.append(str(p))
    return str(demo), str(cp), eps


def test_swap_coverage_from_files(tmp_path):
    demo, cp, eps = _write_layout_files(tmp_path)
    subsets = {"100": {demo: ["demo_0", "demo_1"]}}
    lay = S.read_layouts(episode_files=eps, demo_files=[demo], counterpart_files=[cp], subsets=subsets)
    assert list(lay["originals"].demo) == ["demo_0", "demo_1"]          # the training pool only
    assert list(lay["transformed"].demo) == ["demo_0", "demo_1"]        # counterparts of that pool
    assert sorted(lay["episodes"].cell.unique()) == ["id", "swap"]
    out = {k: str(tmp_path / f"swap.{k}") for k in ("csv", "md", "tex")}
    t = S.make_swap_coverage(outputs=out, episode_files=eps, demo_files=[demo], counterpart_files=[cp],
                             subsets=None, distances_csv=str(tmp_path / "d.csv"))
    r = t.iloc[0]
    # swap bowl at y=-0.2, -0.19; nearest original y=0.1 -> 0.3 / 2 (plate shared, distance 0)
    assert r.median_to_original_cm == pytest.approx(100 * (0.30 + 0.29) / 2 / 2)
    assert r.min_to_transformed_cm == pytest.approx(100 * 0.07 / 2)
    assert "\\toprule" in open(out["tex"]).read()


def test_swap_coverage_from_files_matches_look_alikes_and_adds_success(tmp_path):
    """Stored scenes with two identical bowls: a Swap that exchanges them is at distance 0 from
    the demo it came from once the look-alikes are matched, the counterpart's construction is
    read from its ``transform`` attribute, and the episode table carries the records' success."""
    def scene(a, b):
        return json.dumps({"fixtures": [{"name": "plate", "type": "plate", "pos": [0.1, 0.0], "yaw": 0.0,
                                         "color": None}],
                           "objects": [{"name": "bowl_a", "type": "bowl", "pos": list(a), "yaw": 0.0,
                                        "appearance": None},
                                       {"name": "bowl_b", "type": "bowl", "pos": list(b), "yaw": 0.0,
                                        "appearance": None}], "environment": {}})

    def lay(a, b):
        return json.dumps(_bowls(a, b))
    demo, cp = tmp_path / "spatial_00.hdf5", tmp_path / "cp_spatial_00.hdf5"
    with h5py.File(demo, "w") as f:
        f.attrs.update(suite="spatial", task="spatial_00")
        g = f.create_group("data/demo_0")
        g.attrs.update(layout=lay((0.0, 0.1), (0.0, -0.1)), scene=scene((0.0, 0.1), (0.0, -0.1)))
    with h5py.File(cp, "w") as f:
        f.attrs.update(suite="spatial", task="spatial_00", source_file=demo.name)
        g = f.create_group("data/demo_0")
        g.attrs.update(source_demo="demo_0", transform="mirror_x", layout=lay((0.05, 0.1), (0.05, -0.1)),
                       scene=scene((0.05, 0.1), (0.05, -0.1)))
    eps = []
    for cell, (a, b), info in (("id", ((0.0, 0.1), (0.0, -0.1)), {}),
                               ("swap", ((0.0, -0.1), (0.0, 0.1)), {"swapped": ["bowl_a", "bowl_b"]})):
        p = tmp_path / f"{cell}.hdf5"
        with h5py.File(p, "w") as f:
            f.attrs["kind"] = "ectlab_eval_episodes"
            g = f.create_group("episodes/ep_000000")
            g.attrs.update(suite="spatial", task="spatial_00", cell=cell, episode=0, scene=scene(a, b),
                           info=json.dumps(info))
        eps.append(str(p))
    lay_ = S.read_layouts(episode_files=eps, demo_files=[demo], counterpart_files=[cp])
    assert list(lay_["transformed"]["transform"]) == ["mirror_x"]
    assert list(lay_["episodes"].swapped) == [None, ["bowl_a", "bowl_b"]]
    rec = tmp_path / "rec.parquet"
    frame(episodes("prefix", "standard", 100, 0, "spatial", "swap", 0, 1),
          episodes("prefix", "standard", 100, 1, "spatial", "swap", 1, 1)).drop(columns=["traj"]).to_parquet(rec)
    out = {k: str(tmp_path / f"swap.{k}") for k in ("csv", "md", "tex")}
    per_out = {k: str(tmp_path / f"per.{k}") for k in ("csv", "md", "tex")}
    t = S.make_swap_coverage(outputs=out, episode_files=eps, demo_files=[demo], counterpart_files=[cp],
                             episodes_outputs=per_out, records=[str(rec)])
    r = t.iloc[0]
    assert r.median_to_original_cm == pytest.approx(0.0) and r.within_id_scale_original == 1.0
    assert r.median_by_name_to_transformed_cm == pytest.approx(round(100 * 2 * math.hypot(0.05, 0.2) / 3, 4))
    assert "best permutation" in open(out["tex"]).read()
    per = pd.read_csv(per_out["csv"])
    assert len(per) == 1 and per.cp_mirror_x.iloc[0] == pytest.approx(round(0.1 / 3, 4))
    assert (per.k_prefix_standard_100.iloc[0], per.n_prefix_standard_100.iloc[0]) == (1, 2)
    assert bool(per.permuted.iloc[0]) and "1/2" in open(per_out["md"]).read()


# ----------------------------------------------------------------------------- output writers
def test_latex_booktabs_and_escaping():
    tex = to_latex(pd.DataFrame({"a_b": ["x & y", "50%"], "n": [1, 2]}), caption="c", label="tab:x")
    for rule in ("\\toprule", "\\midrule", "\\bottomrule", "\\begin{tabular}{lr}", "\\label{tab:x}"):
        assert rule in tex
    assert "x \\& y" in tex and "50\\%" in tex and "a\\_b" in tex


def test_make_table_from_parquet_writes_deterministic_files(tmp_path, records):
    paths = []
    for (arch, method, scale), g in records.groupby(["arch", "method", "scale"]):
        for seed, gs in g.groupby("seed"):
            p = tmp_path / f"{arch}_{method}_{scale}_{seed}.parquet"
            gs.to_parquet(p, index=False)
            paths.append(str(p))
    digests = []
    for run in range(2):
        out = {k: str(tmp_path / f"run{run}.{k}") for k in ("csv", "md", "tex")}
        T.make_table("decomposition", outputs=out, records=paths[::-1] if run else paths, B=200, seed=1)
        digests.append([hashlib.sha256(open(out[k], "rb").read()).hexdigest() for k in ("csv", "md", "tex")])
        tex = open(out["tex"]).read()
        assert "\\toprule" in tex and "\\midrule" in tex and "\\bottomrule" in tex
        assert str(tmp_path) not in tex + open(out["md"]).read() + open(out["csv"]).read()
    assert digests[0] == digests[1]
    csv = pd.read_csv(tmp_path / "run0.csv")
    assert len(csv) == 3 and csv.delta_data.round(4).tolist() == [0.05, 0.3, 0.15]


@pytest.mark.parametrize("grid", ["smoke", "standard_only", "cross_only"])
def test_subset_grids_give_fewer_rows(tmp_path, grid):
    if grid == "smoke":         # config/smoke.yaml: one seed, no cross ECT, one sweep point
        counts = {k: {c: v[:1] for c, v in cells.items()} for k, cells in COUNTS.items()}
    elif grid == "standard_only":
        counts = {k: v for k, v in COUNTS.items() if k == ("prefix", "standard", 100)}
    else:
        counts = {("cross", "ect_data", 100): {"swap": (3,)}}
    rec = grid_records(counts, suites=("spatial", "long"))
    labels = rec[list(R.EPISODE_KEYS)].assign(coarse_label="collapse", nn_is_source=False)
    for name, (builder, display, needs, _) in T.TABLES.items():
        args = {"records": [rec], "labels": [labels], "records+labels": [rec, labels]}["+".join(needs)]
        tidy = builder(*args)
        out = {k: str(tmp_path / f"{name}.{k}") for k in ("csv", "md", "tex")}
        Fmt.write_table(tidy, display(tidy), **out)
        assert "\\bottomrule" in open(out["tex"]).read()
    if grid == "smoke":
        assert set(T.decomposition(rec, B=100).arch) == {"prefix"}
        assert set(T.cross_arch(rec).method) == {"standard"}
        assert T.per_seed(rec).sd.isna().all()
    if grid == "standard_only":
        assert len(T.decomposition(rec, B=100)) == 0 and len(T.key_deltas(rec, B=100)) == 0
        assert T.counterfactual_main(rec).gain.isna().all()
    if grid == "cross_only":
        assert len(T.counterfactual_main(rec)) == 2 and T.counterfactual_main(rec).gain.isna().all()
        assert len(T.sweep(rec)) == 0 and len(T.cross_arch(rec)) == 0


def test_bad_records_are_rejected():
    with pytest.raises(ValueError, match="success"):
        T.five_cell(pd.DataFrame({"arch": ["prefix"], "method": ["standard"], "scale": [100], "seed": [0]}))
    rec = frame(episodes("prefix", "standard", 100, 0, "goal", "id", 1, 2))
    rec["success"] = [2, 0]
    with pytest.raises(ValueError, match="0/1"):
        T.five_cell(rec)


def test_stats_config_defaults():
    assert validate_config({})["stats"] == {"bootstrap": 1000, "seed": 0, "alpha": 0.05, "main_scale": 100}


# ----------------------------------------------------------------------------- figures
def test_figures_exist_and_are_byte_identical(tmp_path, records):
    demo, _, _ = _write_layout_files(tmp_path)
    rec = records[records.suite == "spatial"]
    labels = rec[list(R.EPISODE_KEYS)].assign(
        coarse_label=np.where(rec.success, "correct", "source_retrieval"), nn_is_source=True,
        nn_task_euclid="spatial_00")
    digests = []
    for run in range(2):
        d = tmp_path / f"run{run}"
        d.mkdir()
        F.cell_success_figure(rec, [str(d / "cell.png"), str(d / "cell.pdf")])
        F.ect_gains_figure(rec, [str(d / "gains.png")])
        F.trajectory_envelope_figure(rec, [demo], [str(d / "traj.png")], labels=labels)
        F.label_composition_figure(labels, [str(d / "labels.png")])
        files = sorted(d.iterdir())
        assert [p.name for p in files] == ["cell.pdf", "cell.png", "gains.png", "labels.png", "traj.png"]
        assert all(p.stat().st_size > 1000 for p in files)
        assert open(d / "cell.png", "rb").read(8) == b"\x89PNG\r\n\x1a\n"
        assert b"CreationDate" not in open(d / "cell.pdf", "rb").read()
        digests.append([hashlib.sha256(p.read_bytes()).hexdigest() for p in files])
    assert digests[0] == digests[1]


def test_figures_on_empty_input(tmp_path):
    empty = pd.DataFrame(columns=list(R.REQUIRED))
    F.cell_success_figure(empty, [str(tmp_path / "a.png")])
    F.ect_gains_figure(empty, [str(tmp_path / "b.png")])
    F.label_composition_figure(None, [str(tmp_path / "c.png")])
    assert all((tmp_path / n).is_file() for n in ("a.png", "b.png", "c.png"))


def test_envelope_and_medoid():
    paths = [np.array([[0.0, 0.0], [1.0, y]]) for y in (0.0, 0.1, 0.2, 1.0)]
    mean, r = F.envelope(paths, n=3, q=0.5)
    assert mean.shape == (3, 2) and r[0] == 0.0 and r[-1] > 0
    assert F.medoid(paths) in (1, 2)


# ----------------------------------------------------------------------------- workflow
REPO = __import__("pathlib").Path(__file__).resolve().parents[1]
PAPER_RULES = ([f"paper_table_{n}" for n in T.TABLES] + ["paper_table_swap_coverage"]
               + [f"paper_figure_{n}" for n in F.FIGURES])


def test_every_table_and_figure_has_a_report_caption():
    for name in list(T.TABLES) + ["swap_coverage"] + list(F.FIGURES):
        assert (REPO / "workflow" / "report" / f"{name}.rst").is_file(), name
    assert (REPO / "workflow" / "report" / "workflow.rst").is_file()


def test_dry_run_plans_every_paper_target(tmp_path):
    import os
    import re
    import shutil
    import subprocess
    import sys
    from conftest import require_snakemake
    exe = require_snakemake()                # skipped without snakemake; a failure under CI
    for item in ("Snakefile", "workflow", "config"):
        (shutil.copytree if (REPO / item).is_dir() else shutil.copy)(REPO / item, tmp_path / item)
    env = {k: v for k, v in os.environ.items() if k != "MUJOCO_GL"}
    res = subprocess.run([exe, "-n", "tables_all", "figures_all", "--configfile", "config/smoke.yaml"],
                         cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    out = res.stdout + res.stderr
    assert res.returncode == 0, out
    for rule in PAPER_RULES + ["tables_all", "figures_all"]:
        assert len(re.findall(rf"^(?:local)?rule {rule}:", out, re.M)) == 1, rule
    for path in ("results/tables/key_deltas.tex", "results/tables/swap_coverage.md",
                 "results/figures/trajectory_envelope.pdf", "results/figures/label_composition.png"):
        assert path in out, path


def test_replay_reference_row_is_listed_last_without_a_gain():
    rec = pd.concat([grid_records(), frame(episodes("replay", "replay", 100, 0, "spatial", "id", 9, 10),
                                           episodes("replay", "replay", 100, 0, "spatial", "swap", 1, 10))])
    five = T.five_cell(rec)
    last = five[five["suite"] == "spatial"].iloc[-1]
    assert last["method"] == "replay" and last["rate"] in (0.9, 0.1)
    disp = T.five_cell_display(five)
    assert disp.iloc[-1]["Method"] == "Replay (nearest demo)" and disp.iloc[-1]["ID"].startswith("90.0")
    cm = T.counterfactual_main(rec)
    r = cm[(cm["method"] == "replay") & (cm["cell"] == "swap")].iloc[0]
    assert r["rate"] == 0.1 and math.isnan(r["gain"])
