"""Copy the first K stored episodes of every task out of each results/episodes/<suite>/<cell>.hdf5
(a smaller evaluation set for a CPU worked example; both policies then run on the same files)::

    python examples/lerobot_act/subset_episodes.py results/episodes /tmp/episodes_k3 3
"""
import sys
from collections import defaultdict
from pathlib import Path

from ectlab.eval.cells import load_episodes, save_episodes

src, dst, k = Path(sys.argv[1]), Path(sys.argv[2]), int(sys.argv[3])
for f in sorted(src.glob("*/*.hdf5")):
    seen, keep = defaultdict(int), []
    for e in load_episodes(f):
        if seen[e.task] < k:
            seen[e.task] += 1
            keep.append(e)
    save_episodes(dst / f.parent.name / f.name, keep)
    print(f"{f.parent.name}/{f.name}: {len(keep)} episodes ({dict(seen)})")
