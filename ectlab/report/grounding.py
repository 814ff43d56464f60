"""The grounding study's development table (issue 38): every model's success on the
development cells (``id``, the nuisance cells ``sem`` / ``obj`` / ``env`` and the
position-generalization cells ``posgen_{object,place}_{d}``) with seed-level intervals, and
its Delta against Standard of the same architecture with the paper's hierarchical seed
bootstrap, the per-seed successes and the exact McNemar test on shared episodes (the
columns of :func:`ectlab.report.tables.counterfactual_main`, on other cells).

The levers of the study are chosen on these cells only, never on Swap, Task or unseen
cells.  Nothing in the workflow imports this module, so editing it reruns no job::

    python -m ectlab.report.grounding --records results/eval results/posgen \\
        --out docs/data/grounding/development.csv
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Sequence

import numpy as np
import pandas as pd

from ..seeding import derive_seed
from ..stats import _bootstrap_rates, _seed_groups
from .tables import counterfactual_main

#: the development cells of the main evaluation (the posgen cells are found in the records)
DEV_CELLS = ("id", "sem", "obj", "env")


def seed_rate_interval(records: pd.DataFrame, B: int = 1000, seed: int = 0,
                       alpha: float = 0.05) -> tuple[float, float, float]:
    """``(rate, lo, hi)``: the mean over training seeds of the per-seed success rates and
    its hierarchical percentile bootstrap interval (seeds with replacement, then each
    seed's rollouts), as :func:`ectlab.stats.hierarchical_bootstrap_diff` for one model.
    With one seed it is a rollout bootstrap."""
    k, n = _seed_groups(records, "records")
    rate = float(np.mean(k / n))
    reps = _bootstrap_rates(k, n, int(B), np.random.default_rng(seed))
    lo, hi = np.quantile(reps, [alpha / 2, 1 - alpha / 2])
    return rate, float(lo), float(hi)


def load_records(paths: Sequence[str | Path]) -> pd.DataFrame:
    """Every ``*.parquet`` under the given files or directories, concatenated."""
    files: list[Path] = []
    for p in map(Path, paths):
        if p.is_dir():
            files += sorted(p.rglob("*.parquet"))
        elif p.is_file():
            files.append(p)
        else:
            raise FileNotFoundError(f"records path {p} does not exist")
    if not files:
        raise FileNotFoundError(f"no *.parquet records under {', '.join(map(str, paths))}")
    return pd.concat([pd.read_parquet(f) for f in files], ignore_index=True)


def development_table(records: pd.DataFrame, main_scale: int = 100, alpha: float = 0.05, B: int = 1000,
                      seed: int = 0) -> pd.DataFrame:
    """One row per (suite, arch, method, scale, cell) on the development cells: the
    :func:`counterfactual_main` columns (Delta vs Standard with the seed bootstrap, per-seed
    successes, McNemar) plus ``rate_lo`` / ``rate_hi``, the seed-level interval of the rate
    itself (:func:`seed_rate_interval`, generator seeded with
    ``derive_seed(seed, "grounding_dev", arch, method, suite, cell)``)."""
    cells = [c for c in DEV_CELLS if c in set(records["cell"])]
    cells += sorted({c for c in records["cell"] if str(c).startswith("posgen_")},
                    key=lambda c: (c.rsplit("_", 1)[0], float(c.rsplit("_", 1)[1])))
    out = counterfactual_main(records, main_scale=main_scale, alpha=alpha, cells=cells, B=B, seed=seed)
    lo, hi = [], []
    for _, r in out.iterrows():
        g = records[(records["suite"] == r["suite"]) & (records["arch"] == r["arch"])
                    & (records["method"] == r["method"]) & (records["scale"] == r["scale"])
                    & (records["cell"] == r["cell"])]
        _, a, b = seed_rate_interval(g[["seed", "success"]].astype({"success": int}), B=B,
                                     seed=derive_seed(seed, "grounding_dev", r["arch"], r["method"], r["suite"],
                                                      r["cell"]), alpha=alpha)
        lo.append(round(a, 4))
        hi.append(round(b, 4))
    out.insert(out.columns.get_loc("rate") + 1, "rate_lo", lo)
    out.insert(out.columns.get_loc("rate_lo") + 1, "rate_hi", hi)
    return out


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m ectlab.report.grounding", description=__doc__.splitlines()[0])
    ap.add_argument("--records", nargs="+", required=True, help="record files or directories (*.parquet)")
    ap.add_argument("--out", required=True, type=Path, help="CSV to write (a .md beside it)")
    ap.add_argument("--B", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--alpha", type=float, default=0.05)
    args = ap.parse_args(argv)
    tab = development_table(load_records(args.records), alpha=args.alpha, B=args.B, seed=args.seed)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    tab.to_csv(args.out, index=False)
    show = tab.assign(**{
        "rate [seed CI]": [f"{100 * r.rate:.1f} [{100 * r.rate_lo:.1f}, {100 * r.rate_hi:.1f}]" for r in tab.itertuples()],
        "Δ vs Standard [seed CI]": ["" if pd.isna(r.gain) else
                                     f"{100 * r.gain:+.1f} [{100 * r.boot_lo:+.1f}, {100 * r.boot_hi:+.1f}]"
                                     for r in tab.itertuples()]})
    cols = ["suite", "arch", "method", "cell", "rate [seed CI]", "per_seed", "Δ vs Standard [seed CI]"]
    args.out.with_suffix(".md").write_text(show[cols].to_markdown(index=False) + "\n", encoding="utf-8")
    print(f"wrote {args.out} ({len(tab)} rows) and {args.out.with_suffix('.md')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
