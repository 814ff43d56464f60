"""Offline layout probe: does a layout-study model's decode follow its own layout?

A diagnostic of the multi-layout models (paper Sec. 5.3), in the spirit of the grid's
branch accuracy (:mod:`ectlab.training.validation`), on a selection's *training* demos:
it measures what the policy learnt to read from the scene, not generalisation.

For every demo of the selection and every probe time ``t``, the policy decodes one chunk
from the demo's own observation at ``t`` (seeded noise, the same for every decode).  The
decode's displacement (sum of the chunk's first three action dimensions, normalised
units) is matched to the nearest ground-truth chunk among all demos of the same task, in
every layout, at ``t``:

* ``own_layout``: the share of decodes whose nearest chunk comes from the demo's own
  layout (chance: the layout's share of the task's demos, ``chance``);
* ``follows_view``: the agent-view image is replaced by the one of a demo of the *next*
  layout (same rank inside its layout, layouts in sorted order) with proprio, wrist image
  and instruction kept; the share whose nearest chunk comes from the view's layout.  A
  policy that chooses its reach from the agent view scores 1, one that reads its branch
  from proprio or the wrist camera scores near 0.

``python -m ectlab.layout_study.probe POLICY.pt [...] --selections S --selection multi
--embeddings E`` prints one row per model and probe time; the rule ``layout_probe_table``
(part of the ``layout_study`` target) writes ``results/tables/layout_probe.{csv,md}`` for
every model trained on all four layouts and both Standard models (which never saw three
of them: the chance reference).
"""
from __future__ import annotations

import argparse
from typing import Sequence

import numpy as np
import pandas as pd
import torch

from ..io import as_str, open_demo_file
from ..policy.config import CAMERA_KEYS

PROBE_TIMES = (0, 16, 40)     # timesteps decoded (the demos are about 120-145 steps long)


def demo_layouts(files: Sequence[str]) -> dict[str, str]:
    """{file: layout name} from each layout-study demo file's ``layout_name`` attr."""
    out = {}
    for f in files:
        with open_demo_file(f) as h:
            if "layout_name" not in h.attrs:
                raise KeyError(f"{f}: no layout_name attr (not a layout-study demo file)")
            out[f] = as_str(h.attrs["layout_name"])
    return out


def _view_partner(layout: Sequence[str]) -> list[int]:
    """For each member, a member of the next layout (cyclic, sorted names) of the same rank."""
    names = sorted(set(layout))
    by = {n: [j for j, l in enumerate(layout) if l == n] for n in names}
    out = []
    for j, l in enumerate(layout):
        rank = by[l].index(j)
        nxt = by[names[(names.index(l) + 1) % len(names)]]
        out.append(nxt[rank % len(nxt)])
    return out


@torch.no_grad()
def layout_probe(policy, dataset, layouts: Sequence[str], times: Sequence[int] = PROBE_TIMES,
                 seed: int = 0) -> pd.DataFrame:
    """Probe rows (t, own_layout, follows_view, chance, n) of ``policy`` on ``dataset``
    (a :class:`~ectlab.training.dataset.DemoDataset`); ``layouts[i]`` names demo i's layout.
    ``policy`` needs ``cfg.horizon``, ``cfg.action_dim`` and ``sample_actions(batch, noise=)``."""
    from ..training.validation import decode_chunks, rows_batch
    layouts = list(layouts)
    if len(layouts) != dataset.num_demos:
        raise ValueError(f"{len(layouts)} layout names for {dataset.num_demos} demos")
    tasks = [d.task for d in dataset.demos]
    rows = []
    for t in times:
        own, follow, chance = [], [], []
        for task in sorted(set(tasks)):
            ms = [i for i in range(dataset.num_demos) if tasks[i] == task and t < dataset.demo_length[i]]
            lay = [layouts[m] for m in ms]
            if len(set(lay)) < 2:
                continue
            b = rows_batch(dataset, np.array([dataset.example_index(m, t) for m in ms]))
            gt = b["actions"][:, :, :3].sum(1).double()                                 # (k, 3)
            near = torch.cdist(decode_chunks(policy, b, seed)[:, :, :3].sum(1).double().cpu(), gt).argmin(1).numpy()
            own += [lay[near[j]] == lay[j] for j in range(len(ms))]
            chance += [lay.count(lay[j]) / len(lay) for j in range(len(ms))]
            perm = _view_partner(lay)
            bs = dict(b)
            bs[CAMERA_KEYS[0]] = b[CAMERA_KEYS[0]][perm]
            near = torch.cdist(decode_chunks(policy, bs, seed)[:, :, :3].sum(1).double().cpu(), gt).argmin(1).numpy()
            follow += [lay[near[j]] == lay[perm[j]] for j in range(len(ms))]
        rows.append({"t": int(t), "own_layout": float(np.mean(own)) if own else float("nan"),
                     "follows_view": float(np.mean(follow)) if follow else float("nan"),
                     "chance": float(np.mean(chance)) if chance else float("nan"), "n": len(own)})
    return pd.DataFrame(rows)


def probe_model(policy_path: str, selections: str, selection: str, embeddings: str,
                times: Sequence[int] = PROBE_TIMES, seed: int = 0) -> pd.DataFrame:
    """:func:`layout_probe` of one trained model on one selection of a selections file."""
    from ..language.embeddings import load_embeddings
    from ..training.dataset import DemoDataset
    from ..training.checkpoint import load_policy
    from .budgets import read_selection
    sel = read_selection(selections, selection)
    files = sorted(sel)
    lay_of = demo_layouts(files)
    policy = load_policy(policy_path)
    policy.eval()
    ds = DemoDataset(files, [sel[f] for f in files], horizon=policy.cfg.horizon,
                     embeddings=load_embeddings(embeddings))
    return layout_probe(policy, ds, [lay_of[d.file] for d in ds.demos], times, seed)


def write_probe_table(policy_files: Sequence[str], selections: str, embeddings: str, out_csv: str, out_md: str,
                      selection: str = "multi", times: Sequence[int] = PROBE_TIMES, seed: int = 0) -> pd.DataFrame:
    """:func:`probe_model` of every ``.../models/<model>/seed<k>/policy.pt`` on ``selection``;
    one row per model, seed and probe time to CSV, and a Markdown table (mean over seeds)."""
    import os
    from pathlib import Path
    rows = []
    for p in sorted(policy_files):
        model, sd = Path(p).parent.parent.name, Path(p).parent.name
        df = probe_model(p, selections, selection, embeddings, times, seed)
        rows.append(df.assign(model=model, seed=int(sd.removeprefix("seed"))))
    cols = ["model", "seed", "t", "own_layout", "follows_view", "chance", "n"]
    out = pd.concat(rows, ignore_index=True)[cols] if rows else pd.DataFrame(columns=cols)
    for path in (out_csv, out_md):
        os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    out.round(4).to_csv(out_csv, index=False)
    Path(out_md).write_text(probe_markdown(out, selection))
    return out


def probe_markdown(df: pd.DataFrame, selection: str = "multi") -> str:
    """Own-layout share / follows-a-swapped-view share per model and probe time (percent)."""
    ts = sorted(df["t"].unique()) if len(df) else []
    head = (f"**Offline layout probe** (training demos of the `{selection}` selection): decodes whose nearest "
            "expert chunk comes from the demo's own layout / from the layout of a swapped-in agent view, "
            "percent (mean over seeds; chance "
            + (f"{100 * df['chance'].mean():.0f}%" if len(df) else "n/a") + ").\n\n")
    lines = ["| model | " + " | ".join(f"t = {t}" for t in ts) + " |", "|---|" + "---|" * len(ts)]
    for model, g in df.groupby("model", sort=True):
        m = g.groupby("t")[["own_layout", "follows_view"]].mean()
        lines.append(f"| {model} | " + " | ".join(
            f"{100 * m.loc[t, 'own_layout']:.0f} / {100 * m.loc[t, 'follows_view']:.0f}" for t in ts) + " |")
    return head + "\n".join(lines) + "\n"


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("policies", nargs="+", help="policy.pt files of layout-study models")
    ap.add_argument("--selections", default="results/layout_study/selections.json")
    ap.add_argument("--selection", default="multi", help="selection whose demos are probed (default: multi)")
    ap.add_argument("--embeddings", default="results/layout_study/embeddings.npz")
    ap.add_argument("--times", type=int, nargs="+", default=list(PROBE_TIMES))
    a = ap.parse_args(argv)
    torch.set_num_threads(1)
    out = []
    for p in a.policies:
        out.append(probe_model(p, a.selections, a.selection, a.embeddings, a.times).assign(policy=p))
    print(pd.concat(out, ignore_index=True).to_string(index=False, float_format=lambda v: f"{v:.3f}"))


if __name__ == "__main__":
    main()
