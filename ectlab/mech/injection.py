"""Persistent injection of the action model's cache (paper Sec. 4, App. D.3, Table
app_persistent_intervention).

Pairs.  :func:`enumerate_pairs` lists, before any rollout, every ordered (source, target)
pair of a suite's tasks whose target object (the object the target task's first goal
names) is present in the source task's scene and differs from the source task's own goal
object.  Tasks whose goal names no object (opening a drawer) have no target object and
take part in no pair; a pair with the source's own object could not be told apart by
the "closer" criterion below.

Conditions.  Rollout r (r < N) of source task s runs s's stored ``id`` episode r (source
scene, source instruction, the policy unchanged):

* ``control``: the policy reads its own cache, recomputed from the live observation at
  every call (an ordinary rollout; it is shared by every pair with source s);
* ``injected`` (pair (s, t)): at *every* policy call the cache is replaced by one computed
  once from target task t's initial observation (t's ``id`` episode r, first policy
  observation) and t's instruction -- the prefix family's whole per-layer K/V cache, the
  cross family's feature sequence.  The flow noise is the control's (seeded by the source
  episode), so the two conditions differ only through the cache.

Both run through the ordinary rollout runner (:func:`ectlab.eval.rollout.evaluate`) with
:class:`InjectionAdapter`, a :class:`~ectlab.eval.rollout.FlowPolicyAdapter` whose
decode replaces chosen rows' caches.

Outcomes (from the records).  ``closer``: the end effector ends nearer the target object
than the source object (objects at their last recorded position); ``target_shift``: how much
nearer, ``d(ee, source object) - d(ee, target object)``; a pair shifts more under
injection when its mean injected shift exceeds its mean control shift.  Source completion
is the episode's success (its goals are the source task's; LIBERO's termination on
success applies as in every rollout); target completion is the target task's goals
holding at the terminal state of the injected rollout.
"""
from __future__ import annotations

import json
from dataclasses import replace
from typing import Mapping, Sequence

import numpy as np

from ..eval.rollout import FlowPolicyAdapter
from .cache import observation_batch, replace_rows, stack_observations

CONDITIONS = ("control", "injected")


# ----------------------------------------------------------------------------- pairs
def goal_object(spec) -> str | None:
    """The object a task's first goal names (None for a goal on a fixture, e.g. opening a drawer)."""
    g = spec.goals[0]
    return str(g[1]) if g[0] in ("on", "in", "at") else None


def enumerate_pairs(suite: str, tasks: Sequence[str]) -> list[tuple[str, str]]:
    """Every ordered (source, target) pair of ``tasks`` whose target object is in the source
    scene and is not the source's own goal object (module docstring), in task order."""
    from ..tasks.suites import get_task
    specs = {t: get_task(suite, t) for t in tasks}
    out = []
    for s in tasks:
        so = goal_object(specs[s])
        if so is None:
            continue
        present = {o.name for o in specs[s].objects}
        for t in tasks:
            to = goal_object(specs[t])
            if t == s or to is None or to == so or to not in present:
                continue
            out.append((s, t))
    return out


# ----------------------------------------------------------------------------- the adapter
class _CacheReplacer:
    """Stands in for a FlowMatchingPolicy inside :class:`FlowPolicyAdapter`: its decode reads
    the batch's own context with the rows in ``replace`` ({row: one-row context}) swapped."""

    def __init__(self, policy):
        self.inner = policy
        self.replace: dict = {}

    @property
    def cfg(self):
        return self.inner.cfg

    @property
    def device(self):
        return self.inner.device

    def encode(self, batch):
        return self.inner.encode(batch)

    def sample_actions(self, batch, num_steps=None, noise=None, generator=None, context=None, normalized=False):
        live = self.inner.encode(batch) if context is None else context
        ctx = replace_rows(live, self.replace)
        return self.inner.sample_actions(batch, num_steps=num_steps, noise=noise, generator=generator,
                                         context=ctx, normalized=normalized)


class InjectionAdapter(FlowPolicyAdapter):
    """A :class:`FlowPolicyAdapter` that decodes the rows of chosen episodes from a fixed cache.

    ``injections``: {episode key: one-row context} -- at every call, a row of that episode
    decodes from this context instead of the one its observation gives; other rows are
    unchanged.  ``noise_keys``: {episode key: key whose flow noise it uses} (default its
    own), so an injected rollout can share its control's noise.  ``injected_calls`` counts
    the replaced calls per episode key.  Other arguments as for FlowPolicyAdapter.
    """

    def __init__(self, policy, injections: Mapping[str, object] | None = None,
                 noise_keys: Mapping[str, str] | None = None, **kw):
        super().__init__(_CacheReplacer(policy), **kw)
        self.injections = dict(injections or {})
        self.noise_keys = dict(noise_keys or {})
        self.injected_calls: dict[str, int] = {}

    def act(self, obs: dict, texts: list[str], keys=None) -> np.ndarray:
        if keys is None:
            raise ValueError("InjectionAdapter needs the rollout's (episode key, chunk index) keys")
        rows = {}
        for j, (k, _) in enumerate(keys):
            if k in self.injections:
                rows[j] = self.injections[k]
                self.injected_calls[k] = self.injected_calls.get(k, 0) + 1
        self.policy.replace = rows
        try:
            return super().act(obs, texts, keys=[(self.noise_keys.get(k, k), c) for k, c in keys])
        finally:
            self.policy.replace = {}


# ----------------------------------------------------------------------------- the experiment
def injected_cell(target: str) -> str:
    """The ``cell`` of an injected rollout's episode (its key tells pairs apart)."""
    return f"inject:{target}"


def injection_plan(pairs: Sequence[tuple[str, str]], id_episodes: Mapping[tuple[str, int], object], n: int):
    """Episodes of both conditions and what to inject.

    ``id_episodes``: {(task, index): stored ``id`` Episode}.  Returns (episodes, targets,
    noise_keys): the control episode of every (source, r) then the injected episode of every
    (pair, r) -- the source episode with ``cell = inject:<target>`` and the target task's
    goals as its ``source_goals``, so its record's ``source_success`` scores the target --
    ``targets`` {injected key: target Episode whose first observation gives the cache} and
    ``noise_keys`` {injected key: the control's key}."""
    need = sorted({s for s, _ in pairs} | {t for _, t in pairs})
    missing = [(t, r) for t in need for r in range(n) if (t, r) not in id_episodes]
    if missing:
        raise ValueError(f"injection needs id episodes 0..{n - 1} of every paired task; missing {missing[:5]}")
    episodes, targets, noise = [], {}, {}
    for s in sorted({s for s, _ in pairs}, key=need.index):
        episodes += [id_episodes[(s, r)] for r in range(n)]
    for s, t in pairs:
        for r in range(n):
            src, tgt = id_episodes[(s, r)], id_episodes[(t, r)]
            ep = replace(src, cell=injected_cell(t), source_goals=tuple(tuple(g) for g in tgt.goals),
                         info={**src.info, "injected_target": t})
            episodes.append(ep)
            targets[ep.key] = tgt
            noise[ep.key] = src.key
    return episodes, targets, noise


def run_injection(policy, pairs, id_episodes, n: int, cfg, embeddings: Mapping[str, np.ndarray], seed: int,
                  model_info: Mapping | None = None, obs=None) -> list[dict]:
    """Roll out both conditions of every pair (:func:`injection_plan`) in one
    :func:`~ectlab.eval.rollout.evaluate` call; returns the records, each with ``condition``,
    ``source_task``, ``target_task`` (None for controls) and ``rollout``.  ``cfg``: the
    RolloutConfig; ``obs``: an :class:`ectlab.mech.readout.ObservationCache` (default: one
    with ``cfg.settle_steps``)."""
    import torch

    from ..eval.rollout import evaluate
    from .readout import ObservationCache, lang_lookup
    episodes, targets, noise = injection_plan(pairs, id_episodes, n)
    own_obs = obs is None
    obs = obs or ObservationCache(cfg.settle_steps, cfg.image_size)
    lang = lang_lookup(embeddings)
    caches = {}
    try:
        with torch.no_grad():
            for key, tgt in targets.items():
                if tgt.key not in caches:
                    b = observation_batch(policy, stack_observations([obs.get(tgt)]), lang([tgt.instruction]))
                    caches[tgt.key] = policy.encode(b)
    finally:
        if own_obs:
            obs.close()
    adapter = InjectionAdapter(policy, {k: caches[t.key] for k, t in targets.items()}, noise_keys=noise,
                               embeddings=dict(embeddings), seed=seed)
    records = evaluate(adapter, episodes, cfg, model_info=dict(model_info or {}))
    for rec, ep in zip(records, episodes):
        inj = ep.key in targets
        rec.update(condition="injected" if inj else "control", source_task=ep.task,
                   target_task=targets[ep.key].task if inj else None, rollout=int(ep.episode),
                   injected_calls=int(adapter.injected_calls.get(ep.key, 0)))
    return records


# ----------------------------------------------------------------------------- outcomes
def _final_objects(rec) -> dict[str, np.ndarray]:
    objs = rec["objects_traj"]
    objs = json.loads(objs) if isinstance(objs, str) else objs
    return {k: np.asarray(v, dtype=float)[-1] for k, v in objs.items()}


def pair_outcomes(records, pairs: Sequence[tuple[str, str]], suite: str) -> "object":
    """One row per (pair, rollout, condition): end-effector distances to the target and
    source objects, ``closer``, ``target_shift``, source and target completion (module docstring).
    Controls are matched to every pair of their source."""
    import pandas as pd

    from ..tasks.suites import get_task
    rows = records.to_dict("records") if hasattr(records, "to_dict") else list(records)
    ctrl = {(r["source_task"], int(r["rollout"])): r for r in rows if r["condition"] == "control"}
    inj = {(r["source_task"], r["target_task"], int(r["rollout"])): r for r in rows if r["condition"] == "injected"}
    model = [c for c in ("arch", "method", "scale", "seed") if rows and c in rows[0]]
    out = []
    for s, t in pairs:
        so, to = goal_object(get_task(suite, s)), goal_object(get_task(suite, t))
        rollouts = sorted(r for (ss, tt, r) in inj if (ss, tt) == (s, t))
        if not rollouts:
            raise ValueError(f"no injected records for pair ({s}, {t})")
        for r in rollouts:
            for cond, rec in (("control", ctrl.get((s, r))), ("injected", inj[(s, t, r)])):
                if rec is None:
                    raise ValueError(f"no control record for source {s} rollout {r}")
                ee = np.asarray(rec["final_ee_pos"], dtype=float)
                objs = _final_objects(rec)
                d_t, d_s = float(np.linalg.norm(ee - objs[to])), float(np.linalg.norm(ee - objs[so]))
                out.append({**{c: rec[c] for c in model}, "suite": suite, "source_task": s, "target_task": t,
                            "rollout": r, "condition": cond, "d_target": d_t, "d_source": d_s,
                            "closer": d_t < d_s, "target_shift": d_s - d_t, "source_completed": bool(rec["success"]),
                            "target_completed": bool(rec["source_success"]) if cond == "injected" else None,
                            "policy_calls": int(rec["n_policy_calls"]),
                            "injected_calls": int(rec.get("injected_calls", 0) or 0)})
    return pd.DataFrame(out)


def injection_table(outcomes) -> "object":
    """The paper's Table app_persistent_intervention per model: injected closer, control
    closer (of pairs x N rollouts), pairs with a larger shift under injection, pairs with all /
    none of their N injected rollouts closer, control source completion, injected target and
    source completion."""
    import pandas as pd
    df = outcomes
    model = [c for c in ("arch", "method", "scale", "seed") if c in df.columns]
    cols = model + ["suite", "pairs", "rollouts_per_condition", "rollouts", "injected_closer", "control_closer",
                    "pairs_larger_shift", "pairs_all_closer", "pairs_none_closer", "control_completes_source",
                    "injected_completes_target", "injected_completes_source"]
    if not len(df):
        return pd.DataFrame(columns=cols)
    out = []
    for key, g in df.groupby(model + ["suite"], sort=False):
        i, c = g[g.condition == "injected"], g[g.condition == "control"]
        per = i.groupby(["source_task", "target_task"], sort=False)
        n_r = int(per.size().max())
        shift = (i.groupby(["source_task", "target_task"])["target_shift"].mean()
                 - c.groupby(["source_task", "target_task"])["target_shift"].mean())
        closer = per.closer.sum()
        out.append({**dict(zip(model + ["suite"], key if isinstance(key, tuple) else (key,))),
                    "pairs": int(per.ngroups), "rollouts_per_condition": n_r, "rollouts": len(i),
                    "injected_closer": int(i.closer.sum()), "control_closer": int(c.closer.sum()),
                    "pairs_larger_shift": int((shift > 0).sum()), "pairs_all_closer": int((closer == per.size()).sum()),
                    "pairs_none_closer": int((closer == 0).sum()),
                    "control_completes_source": int(c.source_completed.sum()),
                    "injected_completes_target": int(i.target_completed.astype(bool).sum()),
                    "injected_completes_source": int(i.source_completed.sum())})
    return pd.DataFrame(out, columns=cols)
