"""Statistics layer for evaluation results (paper App. I).

Everything here works on per-episode success records (0/1 outcomes) or on
success counts derived from them:

* :func:`wilson` / :func:`wilson_frame` -- Wilson score interval for one
  success rate (via :func:`statsmodels.stats.proportion.proportion_confint`).
* :func:`newcombe` -- Newcombe (1998) hybrid score interval ("method 10") for
  the difference of two independent success rates ``p1 - p2`` (via
  :func:`statsmodels.stats.proportion.confint_proportions_2indep`).
* :func:`newcombe_paired` -- Newcombe (1998b) method 10 for the difference of
  two success rates measured on the same units (paired outcomes).
* :func:`mcnemar_exact` -- exact (binomial) two-sided McNemar p-value from the
  two discordant counts of paired 0/1 outcomes.
* :func:`seed_mean_sd` -- mean and sample SD (``ddof=1``) across training seeds.
* :func:`hierarchical_bootstrap_diff` -- two-level (training seed, then
  rollout) percentile bootstrap for the difference of two methods' success
  rates.
* :func:`fmt_pct` / :func:`fmt_ci` -- percent formatting used by the tables.

Command line::

    python -m ectlab.stats wilson 12 50
    python -m ectlab.stats newcombe 56 70 48 80 --alpha 0.1
"""

from __future__ import annotations

import argparse
import math
import numbers
import sys
from collections.abc import Iterable, Sequence

import numpy as np
import pandas as pd
from statsmodels.stats.proportion import confint_proportions_2indep, proportion_confint

__all__ = [
    "wilson",
    "wilson_frame",
    "newcombe",
    "newcombe_paired",
    "mcnemar_exact",
    "seed_mean_sd",
    "hierarchical_bootstrap_diff",
    "fmt_pct",
    "fmt_ci",
    "main",
]


# ---------------------------------------------------------------------------
# input validation
# ---------------------------------------------------------------------------

def _plain(value):
    """numpy scalar -> Python scalar, so error messages read ``12`` not ``np.int64(12)``."""
    return value.item() if isinstance(value, np.generic) else value


def _check_alpha(alpha) -> float:
    if isinstance(alpha, bool) or not isinstance(alpha, numbers.Real):
        raise ValueError(f"alpha must be a number in (0, 1), got {alpha!r}")
    alpha = float(alpha)
    if not 0.0 < alpha < 1.0:  # also rejects NaN
        raise ValueError(f"alpha must be in (0, 1), got {alpha!r}")
    return alpha


def _as_count(value, name: str) -> int:
    """Return ``value`` as an ``int`` if it is a whole, finite number."""
    value = _plain(value)
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ValueError(f"{name} must be a whole number, got {value!r}")
    fval = float(value)
    if not math.isfinite(fval) or fval != int(fval):
        raise ValueError(f"{name} must be a whole number, got {value!r}")
    return int(fval)


def _check_counts(k, n, k_name: str = "k", n_name: str = "n") -> tuple[int, int]:
    k = _as_count(k, k_name)
    n = _as_count(n, n_name)
    if n < 1:
        raise ValueError(f"{n_name} must be >= 1, got {n_name}={n}")
    if k < 0:
        raise ValueError(f"{k_name} must be >= 0, got {k_name}={k}")
    if k > n:
        raise ValueError(f"{k_name} must be <= {n_name}, got {k_name}={k} > {n_name}={n}")
    return k, n


# ---------------------------------------------------------------------------
# Wilson interval for one proportion
# ---------------------------------------------------------------------------

def wilson(k, n, alpha: float = 0.05) -> tuple[float, float, float]:
    """Success rate ``k/n`` with its two-sided ``1 - alpha`` Wilson score interval.

    Returns ``(p, lo, hi)`` as floats.  Raises :class:`ValueError` unless
    ``k`` and ``n`` are whole numbers with ``0 <= k <= n`` and ``n >= 1``, and
    ``0 < alpha < 1``.
    """
    alpha = _check_alpha(alpha)
    k, n = _check_counts(k, n)
    lo, hi = proportion_confint(k, n, alpha=alpha, method="wilson")
    return k / n, float(lo), float(hi)


def wilson_frame(df: pd.DataFrame, k_col: str, n_col: str, alpha: float = 0.05) -> pd.DataFrame:
    """Return a copy of ``df`` with columns ``rate``, ``lo``, ``hi`` added.

    ``df[k_col]`` holds success counts and ``df[n_col]`` trial counts, one
    proportion per row.  Invalid rows raise :class:`ValueError` naming the
    first offending row (by index label) and its values.
    """
    alpha = _check_alpha(alpha)
    for col in (k_col, n_col):
        if col not in df.columns:
            raise ValueError(f"column {col!r} not in DataFrame (columns: {list(df.columns)})")
    k = pd.to_numeric(df[k_col], errors="coerce").to_numpy(dtype=float)
    n = pd.to_numeric(df[n_col], errors="coerce").to_numpy(dtype=float)
    with np.errstate(invalid="ignore"):
        bad = (
            ~np.isfinite(k) | ~np.isfinite(n)
            | (k != np.round(k)) | (n != np.round(n))
            | (n < 1) | (k < 0) | (k > n)
        )
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise ValueError(
            f"row {_plain(df.index[i])!r}: need whole numbers with 0 <= {k_col} <= {n_col} "
            f"and {n_col} >= 1, got {k_col}={_plain(df[k_col].iloc[i])!r}, "
            f"{n_col}={_plain(df[n_col].iloc[i])!r}"
        )
    out = df.copy()
    if len(out) == 0:
        out["rate"] = pd.Series(dtype=float)
        out["lo"] = pd.Series(dtype=float)
        out["hi"] = pd.Series(dtype=float)
        return out
    lo, hi = proportion_confint(k, n, alpha=alpha, method="wilson")
    out["rate"] = k / n
    out["lo"] = np.asarray(lo, dtype=float)
    out["hi"] = np.asarray(hi, dtype=float)
    return out


# ---------------------------------------------------------------------------
# Newcombe hybrid score interval for p1 - p2
# ---------------------------------------------------------------------------

def newcombe(k1, n1, k2, n2, alpha: float = 0.05) -> tuple[float, float, float]:
    """Difference ``p1 - p2`` (``p1 = k1/n1``, ``p2 = k2/n2``) with Newcombe's interval.

    This is Newcombe's (1998) hybrid score interval, method 10, built from the
    two Wilson intervals ``[l1, u1]`` and ``[l2, u2]``::

        lo = d - sqrt((p1 - l1)**2 + (u2 - p2)**2)
        hi = d + sqrt((u1 - p1)**2 + (p2 - l2)**2)

    statsmodels' ``confint_proportions_2indep(count1, nobs1, count2, nobs2,
    method="newcomb", compare="diff")`` computes exactly this for
    ``diff = p1 - p2`` (sample 1 first), so swapping the two samples negates
    and mirrors the interval.  Returns ``(diff, lo, hi)`` as floats.
    """
    alpha = _check_alpha(alpha)
    k1, n1 = _check_counts(k1, n1, "k1", "n1")
    k2, n2 = _check_counts(k2, n2, "k2", "n2")
    lo, hi = confint_proportions_2indep(
        k1, n1, k2, n2, method="newcomb", compare="diff", alpha=alpha
    )
    return k1 / n1 - k2 / n2, float(lo), float(hi)


# ---------------------------------------------------------------------------
# across-seed summary
# ---------------------------------------------------------------------------

def newcombe_paired(x, y, alpha: float = 0.05) -> tuple[float, float, float]:
    """Difference ``p1 - p2`` of two success rates measured on the same units (``x[i]`` and
    ``y[i]`` are unit i's two binary outcomes), with Newcombe's (1998b) interval for paired
    data, method 10 (the Wilson-based hybrid with a correlation correction, no continuity
    correction)::

        a = #(x & y), b = #(x & ~y), c = #(~x & y), d = #(~x & ~y),  n = a + b + c + d
        p1 = (a + b) / n, p2 = (a + c) / n, [l1, u1], [l2, u2] their Wilson intervals
        phi = (a d - b c) / sqrt((a + b)(c + d)(a + c)(b + d))     (0 if a margin is empty)
        lo = D - sqrt((p1 - l1)^2 - 2 phi (p1 - l1)(u2 - p2) + (u2 - p2)^2)
        hi = D + sqrt((u1 - p1)^2 - 2 phi (u1 - p1)(p2 - l2) + (p2 - l2)^2),   D = p1 - p2

    With phi = 0 it is :func:`newcombe`'s interval for independent samples; a positive
    correlation (the same scenes, the same noise) narrows it.  Returns ``(D, lo, hi)``."""
    alpha = _check_alpha(alpha)
    xa, ya = np.asarray(x, dtype=bool).ravel(), np.asarray(y, dtype=bool).ravel()
    if xa.shape != ya.shape or xa.size == 0:
        raise ValueError(f"newcombe_paired needs two outcome vectors of the same non-zero length, got "
                         f"{xa.size} and {ya.size}")
    a, b = int((xa & ya).sum()), int((xa & ~ya).sum())
    c, d = int((~xa & ya).sum()), int((~xa & ~ya).sum())
    n = a + b + c + d
    p1, l1, u1 = wilson(a + b, n, alpha)
    p2, l2, u2 = wilson(a + c, n, alpha)
    den = (a + b) * (c + d) * (a + c) * (b + d)
    phi = (a * d - b * c) / math.sqrt(den) if den > 0 else 0.0
    diff = (b - c) / n
    lo = diff - math.sqrt(max(0.0, (p1 - l1) ** 2 - 2 * phi * (p1 - l1) * (u2 - p2) + (u2 - p2) ** 2))
    hi = diff + math.sqrt(max(0.0, (u1 - p1) ** 2 - 2 * phi * (u1 - p1) * (p2 - l2) + (p2 - l2) ** 2))
    return diff, lo, hi


def mcnemar_exact(b, c) -> float:
    """Exact two-sided McNemar p-value for paired 0/1 outcomes from the discordant counts:
    ``b`` units where only the first outcome is a success, ``c`` where only the second is.
    Under the null both kinds are equally likely, so ``b ~ Binomial(b + c, 1/2)`` and::

        p = min(1, 2 * P(X <= min(b, c))),   X ~ Binomial(b + c, 1/2)

    (statsmodels' ``mcnemar(..., exact=True)``).  No discordant unit gives ``p = 1``: the
    pairs carry no evidence either way.  The concordant units do not enter."""
    b, c = _as_count(b, "b"), _as_count(c, "c")
    if b < 0 or c < 0:
        raise ValueError(f"discordant counts must be >= 0, got b={b}, c={c}")
    if b + c == 0:
        return 1.0
    from statsmodels.stats.contingency_tables import mcnemar
    return float(min(1.0, mcnemar([[0, b], [c, 0]], exact=True).pvalue))


def seed_mean_sd(rates: Iterable[float]) -> tuple[float, float]:
    """Mean and sample standard deviation (``ddof=1``) of per-seed rates.

    With a single seed the SD is undefined and returned as ``nan``.  An
    empty input, or one containing non-finite values, raises ValueError.
    """
    arr = np.asarray(list(rates) if not isinstance(rates, np.ndarray) else rates, dtype=float).ravel()
    if arr.size == 0:
        raise ValueError("seed_mean_sd needs at least one rate, got none")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"rates must be finite, got {arr.tolist()!r}")
    mean = float(arr.mean())
    sd = float(arr.std(ddof=1)) if arr.size > 1 else float("nan")
    return mean, sd


# ---------------------------------------------------------------------------
# hierarchical bootstrap
# ---------------------------------------------------------------------------

def _seed_groups(records: pd.DataFrame, name: str) -> tuple[np.ndarray, np.ndarray]:
    """Validate ``records`` and return per-seed ``(successes, rollouts)`` counts."""
    if not isinstance(records, pd.DataFrame):
        raise ValueError(f"{name} must be a pandas DataFrame, got {type(records).__name__}")
    missing = [c for c in ("seed", "success") if c not in records.columns]
    if missing:
        raise ValueError(f"{name} is missing column(s) {missing} (columns: {list(records.columns)})")
    if len(records) == 0:
        raise ValueError(f"{name} has no rows")
    if records["seed"].isna().any():
        raise ValueError(f"{name} has missing values in column 'seed'")
    success = pd.to_numeric(records["success"], errors="coerce").to_numpy(dtype=float)
    bad = ~np.isin(success, (0.0, 1.0))  # NaN is not in the set either
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise ValueError(
            f"{name}: column 'success' must be 0/1, got {_plain(records['success'].iloc[i])!r} "
            f"at row {_plain(records.index[i])!r}"
        )
    grouped = pd.Series(success).groupby(records["seed"].to_numpy(), sort=True)
    k = grouped.sum().to_numpy(dtype=np.int64)
    n = grouped.size().to_numpy(dtype=np.int64)
    return k, n


def _bootstrap_rates(k: np.ndarray, n: np.ndarray, B: int, rng: np.random.Generator) -> np.ndarray:
    """``B`` two-level bootstrap replicates of the mean-over-seeds success rate.

    Level 1 draws ``S`` seeds with replacement.  Level 2 resamples, with
    replacement, the ``n_s`` rollouts of each drawn seed ``s``; the number of
    successes among them is exactly ``Binomial(n_s, k_s / n_s)`` (a sum of
    ``n_s`` i.i.d. draws from the seed's empirical 0/1 distribution), so it is
    drawn directly instead of materialising ``n_s`` indices.
    """
    S = k.size
    idx = rng.integers(0, S, size=(B, S))
    nn = n[idx]
    kk = rng.binomial(nn, k[idx] / n[idx])
    return (kk / nn).mean(axis=1)


def hierarchical_bootstrap_diff(
    records_a: pd.DataFrame,
    records_b: pd.DataFrame,
    B: int = 2000,
    seed: int = 0,
    alpha: float = 0.05,
) -> dict:
    """Hierarchical percentile bootstrap for ``rate(a) - rate(b)``.

    ``records_a`` / ``records_b`` have one row per rollout with columns
    ``seed`` (training seed) and ``success`` (0/1); other columns (e.g.
    ``episode``) are ignored.  A method's success rate is the mean over its
    training seeds of the per-seed success rates (seeds weigh equally even if
    their rollout counts differ).

    One bootstrap replicate, independently for each method: resample the
    training seeds with replacement, then resample the rollouts of each
    resampled seed with replacement, and recompute the rate; the replicate is
    ``rate_a* - rate_b*``.  The interval is the ``alpha/2`` and ``1 - alpha/2``
    percentiles of the ``B`` replicates.  The result is fully determined by
    ``seed`` (a :class:`numpy.random.Generator` seeded with it).

    With a single training seed per method the seed level contributes no
    variability and this reduces to an ordinary rollout bootstrap.

    Returns ``dict(diff=..., lo=..., hi=..., B=...)`` where ``diff`` is the
    point estimate on the original data.
    """
    alpha = _check_alpha(alpha)
    if isinstance(B, bool) or not isinstance(B, numbers.Integral) or B < 1:
        raise ValueError(f"B must be a positive integer, got {B!r}")
    B = int(B)
    ka, na = _seed_groups(records_a, "records_a")
    kb, nb = _seed_groups(records_b, "records_b")
    diff = float(np.mean(ka / na) - np.mean(kb / nb))

    rng = np.random.default_rng(seed)
    reps = _bootstrap_rates(ka, na, B, rng) - _bootstrap_rates(kb, nb, B, rng)
    lo, hi = np.quantile(reps, [alpha / 2, 1 - alpha / 2])
    return {"diff": diff, "lo": float(lo), "hi": float(hi), "B": B}


# ---------------------------------------------------------------------------
# formatting
# ---------------------------------------------------------------------------

def _is_missing(x) -> bool:
    return x is None or (isinstance(x, numbers.Real) and not math.isfinite(float(x)))


def fmt_pct(p) -> str:
    """Format a proportion as a percentage with one decimal: ``0.527 -> '52.7'``.

    Missing values (``None``, NaN, inf) give ``''`` -- like empty cells in
    :func:`ectlab.report.table_writers.to_markdown`.  Negative zero is printed as ``'0.0'``.
    """
    if _is_missing(p):
        return ""
    s = f"{100.0 * float(p):.1f}"
    return "0.0" if s == "-0.0" else s


def fmt_ci(lo, hi) -> str:
    """Format an interval in percent: ``(0.483, 0.571) -> '[48.3, 57.1]'``.

    Returns ``''`` if either bound is missing.
    """
    if _is_missing(lo) or _is_missing(hi):
        return ""
    return f"[{fmt_pct(lo)}, {fmt_pct(hi)}]"


# ---------------------------------------------------------------------------
# command line
# ---------------------------------------------------------------------------

def _level(alpha: float) -> str:
    return f"{100 * (1 - alpha):g}%"


def _alpha_arg(text: str) -> float:
    try:
        return _check_alpha(float(text))
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m ectlab.stats",
        description="Confidence intervals for success rates (ectlab statistics layer).",
    )
    sub = parser.add_subparsers(dest="command", required=True)

    def add_alpha(p):
        p.add_argument("--alpha", type=_alpha_arg, default=0.05,
                       help="significance level; the interval has coverage 1 - alpha (default 0.05)")

    p = sub.add_parser("wilson", help="Wilson score interval for K successes out of N")
    p.add_argument("k", type=int, metavar="K")
    p.add_argument("n", type=int, metavar="N")
    add_alpha(p)

    p = sub.add_parser("newcombe", help="Newcombe interval for K1/N1 - K2/N2")
    p.add_argument("k1", type=int, metavar="K1")
    p.add_argument("n1", type=int, metavar="N1")
    p.add_argument("k2", type=int, metavar="K2")
    p.add_argument("n2", type=int, metavar="N2")
    add_alpha(p)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = _build_parser()
    args = parser.parse_args(argv)
    try:
        if args.command == "wilson":
            p, lo, hi = wilson(args.k, args.n, alpha=args.alpha)
            print(f"{args.k}/{args.n} = {p:.3f}  {_level(args.alpha)} Wilson CI [{lo:.3f}, {hi:.3f}]")
        else:  # newcombe
            d, lo, hi = newcombe(args.k1, args.n1, args.k2, args.n2, alpha=args.alpha)
            p1, p2 = args.k1 / args.n1, args.k2 / args.n2
            print(
                f"{args.k1}/{args.n1} - {args.k2}/{args.n2} = {p1:.3f} - {p2:.3f} = {d:+.3f}  "
                f"{_level(args.alpha)} Newcombe CI [{lo:+.3f}, {hi:+.3f}]"
            )
    except ValueError as exc:
        parser.error(str(exc))  # exits with status 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
