"""The grounding study's development table (ectlab.report.grounding)."""
import numpy as np
import pandas as pd
import pytest

from ectlab.report.grounding import development_table, seed_rate_interval
from ectlab.stats import hierarchical_bootstrap_diff


def _records(rates_by_method, n=20, cells=("id", "posgen_object_0", "posgen_object_8")):
    rows = []
    for method, per_seed in rates_by_method.items():
        for seed, p in zip((0, 1, 42), per_seed):
            for cell in cells:
                for ep in range(n):
                    rows.append({"suite": "goal", "task": "goal_01", "arch": "prefix", "method": method,
                                 "scale": 100, "seed": seed, "cell": cell, "episode": ep,
                                 "success": int(ep < round(p * n))})
    return pd.DataFrame(rows)


def test_seed_rate_interval_is_the_hierarchical_bootstrap_of_one_model():
    rec = _records({"standard": (0.5, 0.7, 0.9)})
    rec = rec[rec.cell == "id"][["seed", "success"]]
    rate, lo, hi = seed_rate_interval(rec, B=2000, seed=3)
    assert rate == pytest.approx(0.7)
    zero = pd.DataFrame({"seed": [0] * 5, "success": [0] * 5})   # a reference that never varies
    ref = hierarchical_bootstrap_diff(rec, zero, B=2000, seed=3)
    assert (lo, hi) == pytest.approx((ref["lo"], ref["hi"]))
    assert 0.45 < lo < 0.6 and 0.8 < hi <= 0.95              # the seed spread, not a pooled Wilson
    one = pd.DataFrame({"seed": [0] * 10, "success": [1] * 10})
    assert seed_rate_interval(one) == (1.0, 1.0, 1.0)


def test_development_table_orders_cells_and_gives_seed_deltas():
    rec = _records({"standard": (0.9, 0.8, 0.85), "ect_obj_loss": (0.1, 0.2, 0.15)})
    tab = development_table(rec, B=500)
    assert list(tab[tab.method == "standard"].cell) == ["id", "posgen_object_0", "posgen_object_8"]
    r = tab[(tab.method == "ect_obj_loss") & (tab.cell == "id")].iloc[0]
    assert r.gain == pytest.approx(-0.7) and r.boot_hi < 0 and r.rate_lo <= r.rate <= r.rate_hi
    assert r.per_seed == "2/20, 4/20, 3/20" and r.pairing == "seed+episode"
    assert np.isnan(tab[(tab.method == "standard") & (tab.cell == "id")].iloc[0].gain)
