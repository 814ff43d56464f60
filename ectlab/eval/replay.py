"""The replay reference: open-loop replay of the nearest training demonstration.

The pure retriever of the paper's instruction-keyed model (Eq. lookup_policy): it reads
the delivered instruction only to pick the nearest demonstrated instruction ``k(l)``
(cosine similarity of the frozen sentence embeddings), then, among that task's training
demonstrations, the one whose initial layout is nearest to the episode's (mean planar
distance over the objects and fixtures they share, :func:`layout_distance`), and replays
its recorded actions open loop, ignoring every observation.  After the demo's last action
it holds still (zero motion, the last gripper command).

Its success shows what a policy gets without reading the scene: high on nuisance cells
whose required motion is the demonstrated one, low where the motion must change.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np

from ..io import scene_layout

MODEL_INFO = {"arch": "replay", "method": "replay", "scale": 100, "seed": 0}


def layout_distance(a: Mapping[str, Sequence[float]], b: Mapping[str, Sequence[float]]) -> float:
    """Mean planar (x, y) distance in metres over the names two layouts share; inf if none
    (:func:`ectlab.report.swap_coverage.layout_distance`, which gives NaN there)."""
    from ..report.swap_coverage import layout_distance as mean_planar_distance
    d = mean_planar_distance(a, b)
    return math.inf if math.isnan(d) else d


@dataclass
class BankDemo:
    """One training demonstration of the replay bank: task, instruction, initial layout, actions."""
    task: str
    instruction: str
    layout: dict
    actions: np.ndarray          # (T, 7)


def load_demo_bank(demo_files: Sequence[str], names: Mapping[str, Sequence[str]] | None = None) -> list[BankDemo]:
    """The training demonstrations (``names[file]`` of each file, all when None)."""
    from ..io import as_str, demo_names, json_attr, open_demo_file
    out = []
    for p in demo_files:
        with open_demo_file(p) as f:
            sel = demo_names(f) if names is None or str(p) not in names else list(names[str(p)])
            for n in sel:
                g = f["data"][n]
                lay = g.attrs["layout"]
                instr = g.attrs.get("instruction", f.attrs.get("instruction"))
                out.append(BankDemo(str(g.attrs.get("task", f.attrs.get("task"))),
                                 as_str(instr), json_attr(lay),
                                 np.asarray(g["actions"][()], dtype=np.float64)))
    if not out:
        raise ValueError("replay: no training demonstrations")
    return out


class NearestDemoReplay:
    """``act(obs, texts, keys)`` policy that replays the nearest demo (module docstring).

    Args:
        bank: training demos (:func:`load_demo_bank`).
        episodes: the episodes it will be run on (their scenes pick the demo; looked up by
            ``Episode.key``).
        embeddings: {text: (384,) vector} covering the demos' and the episodes' texts.
        horizon: chunk length returned per call; ``n_exec``: actions executed per call
            (the rollout's), which maps the chunk index to the demo time.
    """

    def __init__(self, bank: Sequence[BankDemo], episodes, embeddings: Mapping[str, np.ndarray], horizon: int = 16,
                 n_exec: int = 8):
        self.bank = list(bank)
        self.horizon, self.n_exec = int(horizon), int(n_exec)
        instr = sorted({d.instruction for d in self.bank})
        missing = [t for t in instr + [e.instruction for e in episodes] if t not in embeddings]
        if missing:
            raise KeyError(f"replay: no embedding for {sorted(set(missing))[:3]}")
        self._instr = instr
        emb = np.stack([np.asarray(embeddings[t], dtype=np.float64) for t in instr])
        self._emb = emb / np.linalg.norm(emb, axis=1, keepdims=True)
        self._embeddings = embeddings
        self.choice: dict[str, int] = {e.key: self._choose(e.instruction, scene_layout(e.scene_json))
                                       for e in episodes}

    def nearest_instruction(self, text: str) -> str:
        v = np.asarray(self._embeddings[text], dtype=np.float64)
        return self._instr[int(np.argmax(self._emb @ (v / np.linalg.norm(v))))]

    def _choose(self, text: str, layout: dict) -> int:
        k = self.nearest_instruction(text)
        cands = [i for i, d in enumerate(self.bank) if d.instruction == k]
        return min(cands, key=lambda i: (layout_distance(layout, self.bank[i].layout), i))

    def act(self, obs: dict, texts: list[str], keys=None) -> np.ndarray:
        if keys is None:
            raise ValueError("NearestDemoReplay needs the episode keys (evaluate passes them)")
        out = np.zeros((len(texts), self.horizon, 7))
        for j, (ep_key, chunk) in enumerate(keys):
            a = self.bank[self.choice[ep_key]].actions
            t0 = int(chunk) * self.n_exec
            seg = a[t0:t0 + self.horizon]
            out[j, :len(seg)] = seg
            out[j, len(seg):, 6] = a[-1, 6]          # hold: no motion, last gripper command
        return out


def evaluate_replay(*, demo_files, subsets: str | None, episode_files, embeddings: str, out_path: str,
                    n_envs: int, n_exec: int, settle_steps: int, horizon, terminate_on_success: bool = True,
                    scale: int = 100) -> dict:
    """Run the replay reference on the stored episodes of one suite; write parquet records
    with ``MODEL_INFO`` as the model fields.  The bank is the ``scale``% training pool of
    ``subsets`` (all demos without it)."""
    from ..language.embeddings import load_embeddings
    from .cells import load_episodes
    from .rollout import RolloutConfig, evaluate, write_records
    names = None
    if subsets:
        with open(subsets) as fh:
            names = json.load(fh)[str(int(scale))]
    eps = [e for p in episode_files for e in load_episodes(p)]
    policy = NearestDemoReplay(load_demo_bank(list(demo_files), names), eps, load_embeddings(embeddings),
                               n_exec=n_exec)
    cfg = RolloutConfig(horizon=horizon, n_exec=n_exec, settle_steps=settle_steps, n_envs=n_envs,
                        terminate_on_success=bool(terminate_on_success))
    records = evaluate(policy, eps, cfg, model_info=dict(MODEL_INFO))
    write_records(records, out_path)
    n = len(records)
    return {"episodes": n, "success_rate": sum(r["success"] for r in records) / max(n, 1)}
