"""Success per cell (pooled over suites) and per group -- ID (id), nuisance (sem, obj, env),
counterfactual (swap, task) -- of the policies in ectlab record files, with Wilson 95%
intervals, as a markdown table::

    python examples/lerobot_act/compare.py records/standard_*.parquet records/act_*.parquet
"""
import sys

from ectlab.eval.cells.registry import CELLS, NUISANCE_CELLS
from ectlab.eval.external import external_table
from ectlab.stats import wilson

GROUPS = {"ID": ("id",), "nuisance": tuple(c for c in NUISANCE_CELLS if c != "id"),
          "counterfactual": tuple(c for c in CELLS if c not in NUISANCE_CELLS)}


def main(paths) -> int:
    t = external_table(paths)
    pols = list(dict.fromkeys(t.policy))
    cols = list(CELLS) + list(GROUPS)
    print("| policy | " + " | ".join(cols) + " |")
    print("|---|" + "---|" * len(cols))
    for p in pols:
        g = t[t.policy == p]
        cells = []
        for c in cols:
            sub = g[g.cell.isin(GROUPS.get(c, (c,)))]
            k, n = int(sub.successes.sum()), int(sub.n.sum())
            _, lo, hi = wilson(k, n)
            cells.append(f"{k}/{n} ({lo:.2f}-{hi:.2f})" if c in GROUPS else f"{k}/{n}")
        print(f"| {p} | " + " | ".join(cells) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
