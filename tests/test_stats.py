"""Tests for ectlab.stats (paper App. I statistics layer)."""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from ectlab import stats
from ectlab.stats import (
    fmt_ci,
    fmt_pct,
    hierarchical_bootstrap_diff,
    mcnemar_exact,
    newcombe,
    newcombe_paired,
    seed_mean_sd,
    wilson,
    wilson_frame,
)

REPO = Path(__file__).resolve().parents[1]

# Two-sided 95% normal quantile, hard-coded so the reference formulas below do
# not depend on scipy/statsmodels.
Z975 = 1.959963984540054


def _z(alpha: float) -> float:
    """Normal quantile 1 - alpha/2 by bisection on math.erf (independent of scipy)."""
    target = 1 - alpha / 2
    lo, hi = 0.0, 10.0
    for _ in range(200):
        mid = (lo + hi) / 2
        if 0.5 * (1 + math.erf(mid / math.sqrt(2))) < target:
            lo = mid
        else:
            hi = mid
    return (lo + hi) / 2


def ref_wilson(k: int, n: int, alpha: float = 0.05) -> tuple[float, float]:
    """Closed-form Wilson score interval (Wilson 1927), written out by hand."""
    z = _z(alpha)
    p = k / n
    denom = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return max(0.0, centre - half), min(1.0, centre + half)


def ref_wilson_quadratic(k: int, n: int, z: float = Z975) -> tuple[float, float]:
    """Wilson bounds as the roots of (p_hat - p)^2 = z^2 p (1 - p) / n."""
    p = k / n
    a = 1 + z * z / n
    b = -(2 * p + z * z / n)
    c = p * p
    disc = math.sqrt(b * b - 4 * a * c)
    return (-b - disc) / (2 * a), (-b + disc) / (2 * a)


def ref_newcombe(k1, n1, k2, n2, alpha=0.05):
    """Newcombe (1998) method 10, by hand from the hand-written Wilson bounds."""
    p1, p2 = k1 / n1, k2 / n2
    l1, u1 = ref_wilson(k1, n1, alpha)
    l2, u2 = ref_wilson(k2, n2, alpha)
    d = p1 - p2
    lo = d - math.sqrt((p1 - l1) ** 2 + (u2 - p2) ** 2)
    hi = d + math.sqrt((u1 - p1) ** 2 + (p2 - l2) ** 2)
    return d, lo, hi


def test_reference_quantile():
    assert _z(0.05) == pytest.approx(Z975, abs=1e-12)


# ---------------------------------------------------------------------------
# Wilson
# ---------------------------------------------------------------------------

def test_wilson_known_values():
    p, lo, hi = wilson(0, 10)
    assert p == 0.0 and lo == 0.0
    assert hi == pytest.approx(0.2775, abs=1e-4)

    p, lo, hi = wilson(5, 10)
    assert p == 0.5
    assert (lo, hi) == pytest.approx((0.2366, 0.7634), abs=1e-4)

    p, lo, hi = wilson(12, 50)
    assert p == pytest.approx(0.24)
    assert (lo, hi) == pytest.approx((0.1430, 0.3741), abs=1e-4)

    p, lo, hi = wilson(10, 10)
    assert (p, hi) == (1.0, 1.0)
    assert lo == pytest.approx(1 - 0.2775, abs=1e-4)


def test_wilson_returns_plain_floats():
    out = wilson(np.int64(3), np.int64(7))
    assert all(type(x) is float for x in out)


@pytest.mark.parametrize("k,n", [(0, 1), (1, 1), (0, 10), (3, 10), (5, 10), (12, 50),
                                 (1, 3), (250, 500), (499, 500), (37, 1000)])
@pytest.mark.parametrize("alpha", [0.05, 0.1, 0.01])
def test_wilson_matches_closed_form(k, n, alpha):
    _, lo, hi = wilson(k, n, alpha=alpha)
    assert (lo, hi) == pytest.approx(ref_wilson(k, n, alpha), abs=1e-10)
    if alpha == 0.05:
        assert (lo, hi) == pytest.approx(ref_wilson_quadratic(k, n), abs=1e-9)


def test_wilson_symmetry_and_alpha_monotone():
    _, lo, hi = wilson(3, 20)
    _, lo2, hi2 = wilson(17, 20)
    assert (lo, hi) == pytest.approx((1 - hi2, 1 - lo2), abs=1e-12)
    _, lo90, hi90 = wilson(3, 20, alpha=0.10)
    assert lo < lo90 < 3 / 20 < hi90 < hi


@pytest.mark.parametrize(
    "k,n,match",
    [(-1, 10, "k=-1"), (11, 10, "k=11"), (0, 0, "n=0"), (1, -5, "n=-5"),
     (2.5, 10, "2.5"), (1, 10.5, "10.5"), (float("nan"), 10, "nan"), ("3", 10, "'3'"),
     (True, 10, "True")],
)
def test_wilson_bad_input(k, n, match):
    with pytest.raises(ValueError, match=match):
        wilson(k, n)


@pytest.mark.parametrize("alpha", [0, 1, -0.1, 1.5, float("nan")])
def test_wilson_bad_alpha(alpha):
    with pytest.raises(ValueError, match="alpha"):
        wilson(1, 10, alpha=alpha)


def test_wilson_accepts_whole_floats():
    assert wilson(5.0, 10.0) == wilson(5, 10)


def test_wilson_frame():
    df = pd.DataFrame({"task": ["a", "b", "c"], "k": [0, 5, 12], "n": [10, 10, 50]},
                      index=[10, 20, 30])
    out = wilson_frame(df, "k", "n")
    assert list(out.columns) == ["task", "k", "n", "rate", "lo", "hi"]
    assert list(out.index) == [10, 20, 30]
    assert "rate" not in df.columns  # input untouched
    for (_, row), (k, n) in zip(out.iterrows(), [(0, 10), (5, 10), (12, 50)]):
        assert (row.rate, row.lo, row.hi) == pytest.approx(wilson(k, n), abs=1e-12)


def test_wilson_frame_alpha_and_empty():
    df = pd.DataFrame({"k": [3], "n": [20]})
    out = wilson_frame(df, "k", "n", alpha=0.1)
    assert (out.lo[0], out.hi[0]) == pytest.approx(wilson(3, 20, alpha=0.1)[1:])
    empty = wilson_frame(pd.DataFrame({"k": [], "n": []}), "k", "n")
    assert list(empty.columns) == ["k", "n", "rate", "lo", "hi"] and len(empty) == 0


def test_wilson_frame_bad_rows():
    df = pd.DataFrame({"k": [1, 12, 3], "n": [10, 10, 10]}, index=["x", "y", "z"])
    with pytest.raises(ValueError, match=r"row 'y'.*k=12.*n=10"):
        wilson_frame(df, "k", "n")
    with pytest.raises(ValueError, match="row 0"):
        wilson_frame(pd.DataFrame({"k": [0], "n": [0]}), "k", "n")
    with pytest.raises(ValueError, match="row 0"):
        wilson_frame(pd.DataFrame({"k": [np.nan], "n": [4]}), "k", "n")
    with pytest.raises(ValueError, match="'kk'"):
        wilson_frame(df, "kk", "n")


# ---------------------------------------------------------------------------
# Newcombe
# ---------------------------------------------------------------------------

def test_newcombe_published_example():
    # Newcombe (1998), Table II example (a): 56/70 vs 48/80, method 10.
    d, lo, hi = newcombe(56, 70, 48, 80)
    assert d == pytest.approx(0.2)
    assert lo == pytest.approx(0.0524, abs=5e-5)
    assert hi == pytest.approx(0.3339, abs=5e-5)


@pytest.mark.parametrize(
    "k1,n1,k2,n2",
    [(56, 70, 48, 80), (48, 80, 56, 70), (9, 10, 3, 10), (6, 7, 2, 7), (5, 56, 0, 29),
     (0, 10, 0, 20), (10, 10, 0, 20), (1, 50, 30, 40), (300, 500, 250, 500), (3, 5, 3, 5)],
)
@pytest.mark.parametrize("alpha", [0.05, 0.1])
def test_newcombe_matches_hand_formula(k1, n1, k2, n2, alpha):
    got = newcombe(k1, n1, k2, n2, alpha=alpha)
    assert got == pytest.approx(ref_newcombe(k1, n1, k2, n2, alpha), abs=1e-10)


def test_newcombe_sign_convention():
    # diff is p1 - p2: sample 1 is the first (k1, n1) pair.
    d, lo, hi = newcombe(9, 10, 3, 10)
    assert d == pytest.approx(0.6) and 0 < lo < d < hi
    d2, lo2, hi2 = newcombe(3, 10, 9, 10)
    assert (d2, lo2, hi2) == pytest.approx((-d, -hi, -lo), abs=1e-12)
    # the interval is asymmetric, so the sign convention is observable
    assert (d - lo) != pytest.approx(hi - d)


def _pairs(a, b, c, d):
    """Outcome vectors with a (1, 1), b (1, 0), c (0, 1) and d (0, 0) pairs."""
    x = [1] * a + [1] * b + [0] * c + [0] * d
    y = [1] * a + [0] * b + [1] * c + [0] * d
    return np.array(x, bool), np.array(y, bool)


def ref_newcombe_paired(a, b, c, d, alpha=0.05):
    """Newcombe (1998b) method 10 for paired data, by hand from the hand-written Wilson bounds."""
    n = a + b + c + d
    p1, p2 = (a + b) / n, (a + c) / n
    l1, u1 = ref_wilson(a + b, n, alpha)
    l2, u2 = ref_wilson(a + c, n, alpha)
    den = (a + b) * (c + d) * (a + c) * (b + d)
    phi = (a * d - b * c) / math.sqrt(den) if den else 0.0
    dl, du = p1 - l1, u2 - p2
    el, eu = u1 - p1, p2 - l2
    return (p1 - p2, p1 - p2 - math.sqrt(max(0.0, dl * dl - 2 * phi * dl * du + du * du)),   # 0 - rounding at
            p1 - p2 + math.sqrt(max(0.0, el * el - 2 * phi * el * eu + eu * eu)))   # phi = 1, equal margins


@pytest.mark.parametrize("table", [(36, 12, 2, 0), (352, 28, 28, 32), (243, 50, 33, 114), (8, 5, 4, 9),
                                   (0, 3, 0, 7), (10, 0, 0, 0), (1, 0, 0, 1)])
def test_newcombe_paired_matches_hand_formula(table):
    got = newcombe_paired(*_pairs(*table))
    assert got == pytest.approx(ref_newcombe_paired(*table), abs=1e-10)
    d, lo, hi = got
    assert -1 <= lo <= d <= hi <= 1


def test_newcombe_paired_reduces_to_newcombe_without_correlation_and_narrows_with_it():
    # a d = b c: phi = 0, so the interval is the independent-samples one of the two margins
    x, y = _pairs(6, 3, 2, 1)
    assert newcombe_paired(x, y) == pytest.approx(newcombe(9, 12, 8, 12), abs=1e-12)
    # the same margins (380/440 and 380/440 -> 352 + 28 each), strongly correlated: narrower
    d, lo, hi = newcombe_paired(*_pairs(352, 28, 28, 32))
    d0, lo0, hi0 = newcombe(380, 440, 380, 440)
    assert d == d0 == 0 and lo0 < lo < 0 < hi < hi0
    # swapping the samples negates and mirrors
    x, y = _pairs(243, 50, 33, 114)
    d, lo, hi = newcombe_paired(x, y)
    assert newcombe_paired(y, x) == pytest.approx((-d, -hi, -lo), abs=1e-12)
    with pytest.raises(ValueError, match="same non-zero length"):
        newcombe_paired([1, 0], [1])


def test_mcnemar_exact_is_the_two_sided_binomial_tail():
    # b = 0, c = 5: 2 * 0.5^5; b = 1, c = 6: 2 * (1 + 7) / 2^7; symmetric in b and c
    assert mcnemar_exact(0, 5) == pytest.approx(2 * 0.5 ** 5, abs=1e-12)
    assert mcnemar_exact(1, 6) == pytest.approx(2 * 8 / 128, abs=1e-12)
    assert mcnemar_exact(6, 1) == mcnemar_exact(1, 6)
    assert mcnemar_exact(3, 3) == 1.0 and mcnemar_exact(0, 0) == 1.0       # no evidence either way
    # b = 2, c = 10: 2 * (1 + 12 + 66) / 4096
    assert mcnemar_exact(2, 10) == pytest.approx(2 * 79 / 4096, abs=1e-12)
    with pytest.raises(ValueError, match="whole number"):
        mcnemar_exact(1.5, 2)
    with pytest.raises(ValueError, match=">= 0"):
        mcnemar_exact(-1, 2)


def test_newcombe_paired_covers_a_correlated_difference_at_the_nominal_rate():
    """Seeded simulation: 2,000 samples of 200 correlated pairs (P(x) = 0.80, P(y) = 0.75,
    outcome correlation about 0.6); the 95% interval covers the true 0.05 in 93-97.5% of them
    (the independent-samples interval over-covers: it ignores the correlation)."""
    rng = np.random.default_rng(0)
    p11, p10, p01 = 0.70, 0.10, 0.05                                    # p00 = 0.15
    cover = cover_ind = 0
    reps = 2000
    for _ in range(reps):
        cells = rng.multinomial(200, [p11, p10, p01, 1 - p11 - p10 - p01])
        _, lo, hi = newcombe_paired(*_pairs(*cells))
        cover += lo <= 0.05 <= hi
        a, b, c, _d = cells
        _, lo0, hi0 = newcombe(a + b, 200, a + c, 200)
        cover_ind += lo0 <= 0.05 <= hi0
    assert 0.93 <= cover / reps <= 0.975, cover / reps
    assert cover_ind / reps > 0.985, cover_ind / reps


def test_newcombe_identical_samples_contain_zero():
    d, lo, hi = newcombe(25, 50, 25, 50)
    assert d == 0 and lo < 0 < hi and lo == pytest.approx(-hi)


@pytest.mark.parametrize(
    "args,match",
    [((11, 10, 1, 10), "k1=11"), ((1, 0, 1, 10), "n1=0"), ((1, 10, -1, 10), "k2=-1"),
     ((1, 10, 5, 4), "k2=5"), ((1, 10, 1, 0), "n2=0"), ((1.5, 10, 1, 10), "1.5")],
)
def test_newcombe_bad_input(args, match):
    with pytest.raises(ValueError, match=match):
        newcombe(*args)


# ---------------------------------------------------------------------------
# across-seed mean / SD
# ---------------------------------------------------------------------------

def test_seed_mean_sd_ddof1():
    mean, sd = seed_mean_sd([0.5, 0.6, 0.7])
    assert mean == pytest.approx(0.6)
    assert sd == pytest.approx(0.1)  # ddof=1; population SD would be 0.0816
    mean, sd = seed_mean_sd(np.array([0.2, 0.4]))
    assert (mean, sd) == pytest.approx((0.3, math.sqrt(0.02)))
    assert seed_mean_sd(pd.Series([1.0, 1.0, 1.0])) == (1.0, 0.0)
    assert seed_mean_sd(r for r in (0.1, 0.3)) == pytest.approx((0.2, math.sqrt(0.02)))


def test_seed_mean_sd_single_seed_and_errors():
    mean, sd = seed_mean_sd([0.42])
    assert mean == 0.42 and math.isnan(sd)
    with pytest.raises(ValueError, match="at least one"):
        seed_mean_sd([])
    with pytest.raises(ValueError, match="finite"):
        seed_mean_sd([0.1, float("nan")])


# ---------------------------------------------------------------------------
# hierarchical bootstrap
# ---------------------------------------------------------------------------

def make_records(rates, n=500, seed=0, seeds=None):
    """Per-rollout records with success rate ``rates[i]`` for training seed i."""
    rng = np.random.default_rng(seed)
    seeds = list(range(len(rates))) if seeds is None else seeds
    frames = []
    for s, r in zip(seeds, rates):
        succ = (rng.random(n) < r).astype(int)
        frames.append(pd.DataFrame({"seed": s, "episode": np.arange(n), "success": succ}))
    return pd.concat(frames, ignore_index=True)


def test_bootstrap_point_estimate_is_mean_of_seed_rates():
    a = pd.DataFrame({"seed": [0] * 4 + [1] * 2, "success": [1, 1, 1, 1, 0, 0]})
    b = pd.DataFrame({"seed": [7] * 3, "success": [1, 0, 0]})
    res = hierarchical_bootstrap_diff(a, b, B=50)
    # seed-level mean: (1.0 + 0.0)/2 = 0.5 (not the pooled 4/6)
    assert res["diff"] == pytest.approx(0.5 - 1 / 3)
    assert res["B"] == 50
    assert set(res) == {"diff", "lo", "hi", "B"}


def test_bootstrap_deterministic_and_seed_dependent():
    a = make_records([0.6, 0.7, 0.65], seed=1)
    b = make_records([0.5, 0.55, 0.6], seed=2)
    r1 = hierarchical_bootstrap_diff(a, b, B=500, seed=123)
    r2 = hierarchical_bootstrap_diff(a, b, B=500, seed=123)
    r3 = hierarchical_bootstrap_diff(a, b, B=500, seed=124)
    assert r1 == r2
    assert (r1["lo"], r1["hi"]) != (r3["lo"], r3["hi"])
    assert r1["diff"] == r3["diff"]
    # row order does not matter
    r4 = hierarchical_bootstrap_diff(a.sample(frac=1, random_state=0), b, B=500, seed=123)
    assert r4 == pytest.approx(r1)


def test_bootstrap_interval_contains_point_estimate():
    a = make_records([0.6, 0.7, 0.65], seed=3)
    b = make_records([0.5, 0.55, 0.6], seed=4)
    for s in range(5):
        res = hierarchical_bootstrap_diff(a, b, B=1000, seed=s)
        assert res["lo"] <= res["diff"] <= res["hi"]
        assert res["lo"] < res["hi"]


def test_bootstrap_large_difference_excludes_zero():
    a = make_records([0.85, 0.9, 0.8], seed=5)
    b = make_records([0.3, 0.35, 0.25], seed=6)
    res = hierarchical_bootstrap_diff(a, b, B=2000, seed=0)
    assert res["diff"] == pytest.approx(0.55, abs=0.05)
    assert 0 < res["lo"] < res["diff"] < res["hi"]


def test_bootstrap_identical_data_contains_zero():
    a = make_records([0.5, 0.7, 0.6], seed=7)
    res = hierarchical_bootstrap_diff(a, a.copy(), B=2000, seed=0)
    assert res["diff"] == 0
    assert res["lo"] < 0 < res["hi"]


def test_bootstrap_alpha_narrows_interval():
    a = make_records([0.6, 0.7, 0.65], seed=8)
    b = make_records([0.5, 0.55, 0.6], seed=9)
    w95 = hierarchical_bootstrap_diff(a, b, B=2000, seed=0, alpha=0.05)
    w80 = hierarchical_bootstrap_diff(a, b, B=2000, seed=0, alpha=0.2)
    assert w95["lo"] < w80["lo"] < w80["hi"] < w95["hi"]


def test_bootstrap_seed_level_variance_widens_interval():
    # Same pooled rate, but heterogeneous seeds must give a wider interval than
    # homogeneous ones: the seed level of the bootstrap is doing something.
    homo = make_records([0.6, 0.6, 0.6], seed=10)
    hetero = make_records([0.3, 0.6, 0.9], seed=10)
    base = make_records([0.5, 0.5, 0.5], seed=11)
    w_homo = hierarchical_bootstrap_diff(homo, base, B=2000, seed=0)
    w_het = hierarchical_bootstrap_diff(hetero, base, B=2000, seed=0)
    assert (w_het["hi"] - w_het["lo"]) > 3 * (w_homo["hi"] - w_homo["lo"])


def _literal_bootstrap_reps(a, b, B, rng):
    """Slow, literal two-level resampling of the 0/1 outcomes themselves."""
    def rate(df):
        groups = [g["success"].to_numpy() for _, g in df.groupby("seed")]
        picks = rng.integers(0, len(groups), size=len(groups))
        return np.mean([rng.choice(groups[i], size=len(groups[i]), replace=True).mean()
                        for i in picks])
    return np.array([rate(a) - rate(b) for _ in range(B)])


def test_bootstrap_agrees_with_literal_resampling():
    # The fast implementation draws each resampled seed's success count from
    # Binomial(n_s, k_s/n_s); check it against literally resampling rollouts.
    a = make_records([0.4, 0.8, 0.6], n=60, seed=12)
    b = make_records([0.5, 0.45], n=80, seed=13)
    lit = _literal_bootstrap_reps(a, b, 3000, np.random.default_rng(99))
    res = hierarchical_bootstrap_diff(a, b, B=20000, seed=0)
    lit_lo, lit_hi = np.quantile(lit, [0.025, 0.975])
    width = lit_hi - lit_lo
    assert res["lo"] == pytest.approx(lit_lo, abs=0.08 * width)
    assert res["hi"] == pytest.approx(lit_hi, abs=0.08 * width)


def test_bootstrap_unequal_rollouts_and_string_seeds():
    a = pd.concat([make_records([0.7], n=100, seeds=["s0"], seed=1),
                   make_records([0.5], n=300, seeds=["s1"], seed=2)], ignore_index=True)
    b = make_records([0.4], n=50, seeds=["only"], seed=3)  # one training seed
    res = hierarchical_bootstrap_diff(a, b, B=500, seed=0)
    ra = np.mean([a[a.seed == s].success.mean() for s in ("s0", "s1")])
    assert res["diff"] == pytest.approx(ra - b.success.mean())
    assert res["lo"] <= res["diff"] <= res["hi"]


def test_bootstrap_bad_input():
    good = make_records([0.5], n=10)
    with pytest.raises(ValueError, match="missing column"):
        hierarchical_bootstrap_diff(good.drop(columns="seed"), good)
    with pytest.raises(ValueError, match="records_b.*no rows"):
        hierarchical_bootstrap_diff(good, good.iloc[:0])
    bad = good.copy()
    bad.loc[3, "success"] = 2
    with pytest.raises(ValueError, match="0/1"):
        hierarchical_bootstrap_diff(bad, good)
    bad = good.astype({"success": float})
    bad.loc[4, "success"] = np.nan
    with pytest.raises(ValueError, match="0/1"):
        hierarchical_bootstrap_diff(good, bad)
    with pytest.raises(ValueError, match="B must"):
        hierarchical_bootstrap_diff(good, good, B=0)
    with pytest.raises(ValueError, match="alpha"):
        hierarchical_bootstrap_diff(good, good, alpha=1.0)
    with pytest.raises(ValueError, match="DataFrame"):
        hierarchical_bootstrap_diff([1, 0], good)


def test_bootstrap_accepts_bool_success():
    a = make_records([0.7, 0.6], n=50, seed=16)
    res_int = hierarchical_bootstrap_diff(a, a, B=200, seed=1)
    res_bool = hierarchical_bootstrap_diff(a.astype({"success": bool}), a, B=200, seed=1)
    assert res_int == res_bool


# ---------------------------------------------------------------------------
# formatting
# ---------------------------------------------------------------------------

def test_fmt_pct_and_ci():
    assert fmt_pct(0.527) == "52.7"
    assert fmt_pct(1.0) == "100.0"
    assert fmt_pct(0) == "0.0"
    assert fmt_pct(-0.0001) == "0.0"
    assert fmt_pct(-0.052) == "-5.2"
    assert fmt_pct(np.float64(0.2366)) == "23.7"
    assert fmt_ci(0.483, 0.571) == "[48.3, 57.1]"
    assert fmt_ci(-0.05, 0.1) == "[-5.0, 10.0]"
    assert fmt_pct(float("nan")) == "" and fmt_pct(None) == ""
    assert fmt_ci(float("nan"), 0.5) == ""


# ---------------------------------------------------------------------------
# CLI
# ---------------------------------------------------------------------------

def run_cli(*args):
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.run([sys.executable, "-m", "ectlab.stats", *args], capture_output=True,
                          text=True, cwd=REPO, env=env, timeout=120)


def test_cli_wilson():
    r = run_cli("wilson", "12", "50")
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "12/50 = 0.240  95% Wilson CI [0.143, 0.374]"


def test_cli_wilson_alpha():
    r = run_cli("wilson", "12", "50", "--alpha", "0.1")
    assert r.returncode == 0, r.stderr
    _, lo, hi = wilson(12, 50, alpha=0.1)
    assert r.stdout.strip() == f"12/50 = 0.240  90% Wilson CI [{lo:.3f}, {hi:.3f}]"


def test_cli_newcombe():
    r = run_cli("newcombe", "56", "70", "48", "80")
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == (
        "56/70 - 48/80 = 0.800 - 0.600 = +0.200  95% Newcombe CI [+0.052, +0.334]"
    )


@pytest.mark.parametrize(
    "args,msg",
    [(["wilson", "11", "10"], "k=11"), (["wilson", "1", "0"], "n=0"),
     (["newcombe", "1", "10", "12", "10"], "k2=12"), (["wilson", "x", "10"], "invalid int"),
     (["wilson", "1", "10", "--alpha", "2"], "alpha"), ([], "command")],
)
def test_cli_bad_input(args, msg, capsys):
    # in-process (fast); argparse exits with status 2 and a message, no traceback
    with pytest.raises(SystemExit) as exc:
        stats.main(args)
    assert exc.value.code == 2
    assert msg in capsys.readouterr().err


def test_cli_bad_input_subprocess():
    r = run_cli("wilson", "11", "10")
    assert r.returncode == 2
    assert "k must be <= n, got k=11 > n=10" in r.stderr
    assert "Traceback" not in r.stderr and r.stdout == ""


def test_main_in_process(capsys):
    assert stats.main(["wilson", "0", "10"]) == 0
    assert capsys.readouterr().out.strip() == "0/10 = 0.000  95% Wilson CI [0.000, 0.278]"
