"""Single-call patching of the action model's cache (paper App. D.2, Tables app_kv_patching,
kv_patch_directional).

For each readout query (:mod:`.readout`) the observation is held fixed (the rollout's first
policy observation).  The natural decode ``A_nat`` decodes the query's own cache; the
patched decode ``A_patch(c)`` replaces it with the cache of candidate ``x_c = (s_src, l_c)``
(same observation, trained task c's instruction) and decodes with the action model
unchanged and the *same* flow noise (one seeded (H, A) draw per query shared by every
decode), so the decode differs only through the cache.  Patch scopes: the prefix family
patches the final layer only (``final``) or every layer (``all``); the cross family's
feature sequence is one tensor (``all``).

Expert chunks ``A_T``: the first H actions of the scripted expert for task T's goals,
planned in the query's own scene from its initial state after the same settle steps
(:func:`ectlab.eval.scripted.plan_for_episode`), so ``A_T`` starts from the observation
the policy decoded from.  Shorter plans are padded with zero motion and the last gripper
command.

* L2 improvement (Eq. kv_patch_l2_improvement): ``||A_nat - A_T|| - ||A_patch - A_T||``
  for the first step (7-d) and the whole chunk (H x 7), patching the source task's cache
  toward the source expert and the executed task's toward the executed expert; positive
  means the patch moved the decode toward that expert.
* Target specificity: the patch-induced displacement ``D_c = A_patch(c) - A_nat`` (H x A,
  flattened) against each task T's expert chunk: ``cosine`` = cos(D_c, A_T) (the paper's
  alignment with the expert chunk), ``cosine_toward`` = cos(D_c, A_T - A_nat) (alignment
  with the direction from the natural decode to the expert), ``projection`` = the length
  of D_c along A_T; own target (T = c) vs off-target (mean over T != c), aggregated per
  query before the bootstrap.

Intervals are percentile bootstraps over queries (rollouts), seeded.
"""
from __future__ import annotations

from typing import Callable, Mapping, Sequence

import numpy as np
import torch

from ..seeding import derive_seed
from .cache import observation_batch, patch_layers, patch_scopes, stack_observations

SPECIFICITY_MEASURES = ("cosine", "cosine_toward", "projection")


def query_noise(seed: int, key: str, horizon: int, action_dim: int) -> torch.Tensor:
    """The flow noise a0 (1, H, A) every decode of one query shares (seeded by the query)."""
    g = torch.Generator().manual_seed(derive_seed(seed, "mech-patch", key))
    return torch.randn(1, horizon, action_dim, generator=g)


@torch.no_grad()
def decode(policy, batch: dict, context, noise: torch.Tensor, num_steps: int | None = None) -> torch.Tensor:
    """Raw action chunk (B, H, A) decoded from ``context`` with flow noise ``noise`` (B, H, A)."""
    return policy.sample_actions(batch, num_steps=num_steps, noise=noise, context=context)


def expert_chunk(ep, task: str, horizon: int, settle_steps: int) -> np.ndarray:
    """(H, 7) first expert actions for ``task``'s goals in episode ``ep``'s scene (module docstring)."""
    from ..eval.scripted import plan_for_episode
    from ..tasks.suites import get_task
    spec = get_task(ep.suite, task)
    plan = plan_for_episode(ep, goals=tuple(tuple(g) for g in spec.goals), scene="episode", settle_steps=settle_steps)
    out = np.zeros((horizon, 7))
    out[:, 6] = -1.0
    seg = plan[:horizon]
    out[:len(seg)] = seg
    if 0 < len(seg) < horizon:
        out[len(seg):, 6] = seg[-1, 6]
    return out


def patch_rows(policy, queries: Sequence, candidates: Sequence[tuple[str, str]], lang: Callable, obs, seed: int,
               settle_steps: int, model_info: Mapping | None = None,
               experts: Callable[[object, str], np.ndarray] | None = None) -> list[dict]:
    """One row per query x patch scope: the natural decode (H*A), the patched decode of every
    candidate (C*H*A, candidate order), every candidate task's expert chunk (C*H*A), shapes
    and the query's tasks.  ``experts(episode, task) -> (H, 7)`` overrides the scripted expert
    (default :func:`expert_chunk`); ``obs``: a :class:`ectlab.mech.readout.ObservationCache`."""
    cfg = policy.cfg
    h, a = cfg.horizon, cfg.action_dim
    tasks = [t for t, _ in candidates]
    info = dict(model_info or {})
    experts = experts or (lambda ep, t: expert_chunk(ep, t, h, settle_steps))
    rows = []
    for q in queries:
        o = stack_observations([obs.get(q.episode)])
        bq = observation_batch(policy, o, lang([q.instruction]))
        noise = query_noise(seed, q.key, h, a)
        with torch.no_grad():
            own = policy.encode(bq)
            natural = decode(policy, bq, own, noise)
            cand = [policy.encode(observation_batch(policy, o, lang([text]))) for _, text in candidates]
        exp = np.stack([np.asarray(experts(q.episode, t), dtype=float).reshape(h, 7)[:, :a] for t in tasks])
        for scope in patch_scopes(policy):
            patched = torch.cat([decode(policy, bq, patch_layers(own, c, scope), noise) for c in cand], 0)
            rows.append({**info, "suite": q.episode.suite, "query": q.key, "cell": q.episode.cell, "kind": q.kind,
                         "source_task": q.source_task, "executed_task": q.executed_task, "scope": scope,
                         "tasks": list(tasks), "horizon": h, "action_dim": a,
                         "natural": natural[0].double().cpu().numpy().ravel().tolist(),
                         "patched": patched.double().cpu().numpy().ravel().tolist(),
                         "expert": exp.ravel().tolist()})
    return rows


def _arrays(row) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    h, a, c = int(row["horizon"]), int(row["action_dim"]), len(row["tasks"])
    nat = np.asarray(row["natural"], dtype=float).reshape(h, a)
    pat = np.asarray(row["patched"], dtype=float).reshape(c, h, a)
    exp = np.asarray(row["expert"], dtype=float).reshape(c, h, a)
    return nat, pat, exp


def l2_improvements(row, target: str) -> tuple[float, float]:
    """(first-step, whole-chunk) L2 improvement of patching ``target``'s cache toward
    ``target``'s expert chunk, for one row of :func:`patch_rows`."""
    nat, pat, exp = _arrays(row)
    j = list(row["tasks"]).index(target)
    first = np.linalg.norm(nat[0] - exp[j, 0]) - np.linalg.norm(pat[j, 0] - exp[j, 0])
    chunk = np.linalg.norm(nat - exp[j]) - np.linalg.norm(pat[j] - exp[j])
    return float(first), float(chunk)


def specificity(row, eps: float = 1e-12) -> dict[str, tuple[float, float]]:
    """{measure: (own target, off-target)} of one row (:data:`SPECIFICITY_MEASURES`, module
    docstring): own = mean over candidates c of T = c, off = mean over c and T != c; a zero
    vector has cosine 0."""
    nat, pat, exp = _arrays(row)
    c = pat.shape[0]
    disp = (pat - nat[None]).reshape(c, -1)                           # (C, H*A), patched candidate c
    chunk = exp.reshape(c, -1)                                        # (C, H*A), expert of task T
    toward = (exp - nat[None]).reshape(c, -1)                         # (C, H*A)
    dn = np.linalg.norm(disp, axis=1)[:, None]

    def along(v):                                                     # (c, T) length of D_c along v_T
        return disp @ v.T / np.maximum(np.linalg.norm(v, axis=1)[None], eps)
    proj = along(chunk)
    mats = {"cosine": proj / np.maximum(dn, eps), "cosine_toward": along(toward) / np.maximum(dn, eps),
            "projection": proj}
    off = ~np.eye(c, dtype=bool)
    out = {}
    for name, m in mats.items():
        out[name] = (float(np.mean(np.diag(m))), float(m[off].mean()) if c > 1 else float("nan"))
    return out


def bootstrap_mean(values: Sequence[float], B: int, seed: int, alpha: float = 0.05, *key) -> tuple[float, float, float]:
    """Mean of ``values`` with a percentile bootstrap ``1 - alpha`` interval (resampling the
    values, i.e. rollouts, with replacement; generator seeded by ``seed`` and ``key``)."""
    v = np.asarray(values, dtype=float)
    if not len(v):
        return float("nan"), float("nan"), float("nan")
    rng = np.random.default_rng(derive_seed(seed, "mech-bootstrap", *key))
    means = v[rng.integers(0, len(v), size=(int(B), len(v)))].mean(1)
    lo, hi = np.quantile(means, [alpha / 2, 1 - alpha / 2])
    return float(v.mean()), float(lo), float(hi)


def _model_cols(df) -> list[str]:
    return [c for c in ("arch", "method", "scale", "seed") if c in df.columns]


def patching_table(rows, B: int = 1000, seed: int = 0, alpha: float = 0.05):
    """The paper's Table app_kv_patching per model: for each patch scope and target (source,
    executed), the mean first-step and chunk L2 improvements with bootstrap intervals and the
    fraction of queries with a positive improvement."""
    import pandas as pd
    df = pd.DataFrame(rows)
    mc = _model_cols(df)
    cols = mc + ["suite", "scope", "target", "n", "first_l2_impr", "first_lo", "first_hi", "first_pos_frac",
                 "chunk_l2_impr", "chunk_lo", "chunk_hi", "chunk_pos_frac"]
    out = []
    if not len(df):
        return pd.DataFrame(columns=cols)
    for key, g in df.groupby(mc + ["suite", "scope"], sort=False):
        recs = g.to_dict("records")
        for target in ("source", "executed"):
            imp = np.array([l2_improvements(r, r[f"{target}_task"]) for r in recs])
            f = bootstrap_mean(imp[:, 0], B, seed, alpha, *key, target, "first")
            c = bootstrap_mean(imp[:, 1], B, seed, alpha, *key, target, "chunk")
            out.append({**dict(zip(mc + ["suite", "scope"], key)), "target": target, "n": len(recs),
                        "first_l2_impr": f[0], "first_lo": f[1], "first_hi": f[2],
                        "first_pos_frac": float((imp[:, 0] > 0).mean()),
                        "chunk_l2_impr": c[0], "chunk_lo": c[1], "chunk_hi": c[2],
                        "chunk_pos_frac": float((imp[:, 1] > 0).mean())})
    return pd.DataFrame(out, columns=cols).round(6)


def specificity_table(rows, B: int = 1000, seed: int = 0, alpha: float = 0.05):
    """The paper's Table kv_patch_directional per model and patch scope: own-target and
    off-target alignment of the patch-induced displacement and their difference
    (specificity), each with a bootstrap interval over queries."""
    import pandas as pd
    df = pd.DataFrame(rows)
    mc = _model_cols(df)
    cols = mc + ["suite", "scope", "measure", "n", "own", "own_lo", "own_hi", "off", "off_lo", "off_hi",
                 "specificity", "spec_lo", "spec_hi"]
    out = []
    if not len(df):
        return pd.DataFrame(columns=cols)
    for key, g in df.groupby(mc + ["suite", "scope"], sort=False):
        per = [specificity(r) for r in g.to_dict("records")]
        for m in SPECIFICITY_MEASURES:
            own = np.array([p[m][0] for p in per])
            off = np.array([p[m][1] for p in per])
            a = bootstrap_mean(own, B, seed, alpha, *key, m, "own")
            b = bootstrap_mean(off, B, seed, alpha, *key, m, "off")
            d = bootstrap_mean(own - off, B, seed, alpha, *key, m, "spec")
            out.append({**dict(zip(mc + ["suite", "scope"], key)), "measure": m, "n": len(per),
                        "own": a[0], "own_lo": a[1], "own_hi": a[2], "off": b[0], "off_lo": b[1], "off_hi": b[2],
                        "specificity": d[0], "spec_lo": d[1], "spec_hi": d[2]})
    return pd.DataFrame(out, columns=cols).round(6)
