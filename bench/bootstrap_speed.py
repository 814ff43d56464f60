#!/usr/bin/env python
"""Seconds per hierarchical seed bootstrap (``ectlab.stats.hierarchical_bootstrap_diff``)
against a plain-Python reference loop of the same two-level resampling, measured in the
same run; prints both and their ratio (replaces a wall-time unit test).

    python bench/bootstrap_speed.py [--B 2000] [--rollouts 500] [--seeds 3]
"""
from __future__ import annotations

import argparse
import time

import numpy as np
import pandas as pd

from ectlab.stats import hierarchical_bootstrap_diff


def records(rates, n, seed):
    rng = np.random.default_rng(seed)
    return pd.concat([pd.DataFrame({"seed": s, "success": (rng.random(n) < r).astype(int)})
                      for s, r in enumerate(rates)], ignore_index=True)


def reference(a: pd.DataFrame, b: pd.DataFrame, B: int, seed: int) -> np.ndarray:
    """The same estimator as a Python loop over replicates, seeds and rollouts."""
    rng = np.random.default_rng(seed)

    def groups(df):
        return [g.success.to_numpy() for _, g in df.groupby("seed")]

    ga, gb = groups(a), groups(b)
    out = np.empty(B)
    for i in range(B):
        rates = []
        for gs in (ga, gb):
            picks = rng.integers(len(gs), size=len(gs))
            rates.append(np.mean([gs[k][rng.integers(len(gs[k]), size=len(gs[k]))].mean() for k in picks]))
        out[i] = rates[0] - rates[1]
    return out


def timed(fn, repeat):
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--B", type=int, default=2000)
    ap.add_argument("--rollouts", type=int, default=500)
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args(argv)
    ra = records(np.linspace(0.6, 0.7, a.seeds), a.rollouts, 14)
    rb = records(np.linspace(0.5, 0.6, a.seeds), a.rollouts, 15)
    t_lib = timed(lambda: hierarchical_bootstrap_diff(ra, rb, B=a.B, seed=0), a.repeat)
    t_ref = timed(lambda: reference(ra, rb, a.B, 0), a.repeat)
    res = hierarchical_bootstrap_diff(ra, rb, B=a.B, seed=0)
    ref = reference(ra, rb, a.B, 0)
    print(f"B={a.B} seeds={a.seeds} rollouts/seed={a.rollouts}")
    print(f"ectlab.stats bootstrap : {t_lib * 1000:8.1f} ms  interval [{res['lo']:+.4f}, {res['hi']:+.4f}]")
    print(f"python reference loop  : {t_ref * 1000:8.1f} ms  interval [{np.percentile(ref, 2.5):+.4f}, "
          f"{np.percentile(ref, 97.5):+.4f}]")
    print(f"speed-up (reference / ectlab): {t_ref / t_lib:.1f}x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
