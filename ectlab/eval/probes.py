"""Targeted behavioural probes (paper App. C, Table app_perturbation_rules).

Each probe rule is a named, seeded episode generator over a source task: episode ``i``
starts from the same base scene as every cell's episode ``i`` (:func:`cells.base_scene`),
the rule's own draws use ``derive_seed(seed, "probe", suite, task, rule, i)``, and the
episode is kept only if the scene is valid and the changed requirement differs from the
demonstrated one.  The rules, per suite (suite-local ids as in the paper):

=========  ===========================  =================================================
suite      rule                         perturbation
=========  ===========================  =================================================
Spatial    ``R_s1`` object              another (non-bowl) object named instead of the bowl
           ``R_s2_other`` relation      the location clause reworded so that it names the
                                        *other* bowl (scene unchanged)
           ``R_s2_same`` relation       reworded, still naming the same bowl (the familiar
                                        behaviour stays valid)
           ``R_s3`` destination         another destination (basket / cabinet top)
Object     ``R_o1`` swap                the target's position exchanged with another object
           ``R_o2`` shift               the target shifted 10 cm, instruction unchanged
                                        (the familiar behaviour stays valid if it tracks)
Goal       ``R_g1`` .. ``R_g4``         a new goal in the same scene changing the verb, the
                                        object, the destination, or several fields
Long       ``R_10_1`` / ``R_10_2``      one stage's object / destination replaced
=========  ===========================  =================================================

``FAMILIAR_VALID`` lists the rules under which the familiar behaviour can remain correct;
the paper's headline retrieval-like share (87% of 291 probes) excludes them.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np

from ..seeding import derive_seed
from ..tasks.suites import get_task
from . import instruction_grammar as lang
from .cells import (SPATIAL_MARGIN, Episode, with_pos, base_scene, goal_options,
                    initial_state, invalid_reason, requirement_change, task_options, task_text, all_task_instructions)

PROBE_RULES = {
    "spatial": ("R_s1", "R_s2_other", "R_s2_same", "R_s3"),
    "object": ("R_o1", "R_o2"),
    "goal": ("R_g1", "R_g2", "R_g3", "R_g4"),
    "long": ("R_10_1", "R_10_2"),
}
FAMILIAR_VALID = ("R_s2_same", "R_o2")
SHIFT = 0.10                 # m, R_o2
MIN_CHANGE = 0.05            # m: the changed requirement must move the target at least this much
#: Location clauses the Spatial rewording draws from (landmarks absent from a scene are skipped).
SPATIAL_RELATIONS = ("next to the plate", "next to the basket", "farthest from the plate",
                     "farthest from the basket", "at the center of the table", "between the plate and the basket",
                     "in front of the cabinet", "next to the cabinet", "closest to the plate", "closest to the basket")


def _spatial_relation_options(spec, base, same: bool) -> list[tuple[str, tuple]]:
    """(text, goals) rewordings of the location clause that pick the other bowl (``same``
    False) or the same bowl (True) by at least SPATIAL_MARGIN."""
    src_rel = lang.spatial_relation(spec.instruction)
    ents = lang.layout(base)
    banned = all_task_instructions()
    target = spec.goals[0][1]
    out = []
    for rel in SPATIAL_RELATIONS:
        if rel == src_rel:
            continue
        text = f"pick up the black bowl {rel} and place it on the plate"
        if text in banned:
            continue
        try:
            res = lang.resolve_np(f"the black bowl {rel}", ents)
        except lang.InstructionError:
            continue
        if res.name is None or res.margin < SPATIAL_MARGIN or (res.name == target) != same:
            continue
        out.append((text, (("on", res.name, spec.goals[0][2]),)))
    return out


def probe_options(spec, base, rule: str) -> list[tuple[str, tuple, object]]:
    """(delivered text, goals, scene) options of ``rule`` for ``spec`` in ``base``."""
    suite = spec.suite
    if rule not in PROBE_RULES.get(suite, ()):
        raise ValueError(f"unknown probe rule {rule!r} for suite {suite!r}; known: {PROBE_RULES.get(suite)}")
    if rule in ("R_s2_other", "R_s2_same"):
        return [(t, g, base) for t, g in _spatial_relation_options(spec, base, same=rule == "R_s2_same")]
    if rule == "R_s1":
        nps = lang.noun_phrases(spec)
        dest = spec.goals[0][2]
        return [(lang.render_instruction((("on", o.name, dest),), nps, base, "pick_place"), (("on", o.name, dest),),
                 base) for o in base.objects if o.type != "bowl"]
    if rule == "R_o1":
        g = spec.goals[0]
        out = []
        for o in base.objects:
            if o.name == g[1]:
                continue
            scene = with_pos(base, {g[1]: base.object(o.name).pos, o.name: base.object(g[1]).pos})
            out.append((spec.instruction, tuple(spec.goals), scene))
        return out
    if rule == "R_o2":
        g = spec.goals[0]
        p = base.object(g[1]).pos
        return [(spec.instruction, tuple(spec.goals),
                 with_pos(base, {g[1]: (p[0] + SHIFT * np.cos(a), p[1] + SHIFT * np.sin(a))}))
                for a in np.arange(16) * (2 * np.pi / 16)]
    if suite == "goal":
        opts = goal_options(spec, base)
    else:
        opts = task_options(spec, base)
    return [(task_text(spec, gs, base), gs, base) for r, gs in opts if r == rule]


def make_probe_episodes(suite: str, task: str, rule: str, n: int, seed: int, image_size: int = 64,
                        control_hz: float = 20.0, physics_dt: float = 0.002,
                        env_cache: dict | None = None) -> list[Episode]:
    """Up to ``n`` probe episodes of one rule for one source task (cell ``"probe"``); an
    episode index whose base scene admits no valid option is skipped (``info["rule"]``
    names the rule)."""
    spec = get_task(suite, task)
    cache = env_cache if env_cache is not None else {}
    out = []
    for i in range(n):
        base = base_scene(spec, seed, i)
        rng = np.random.default_rng(derive_seed(seed, "probe", suite, task, rule, i))
        opts = probe_options(spec, base, rule)
        chosen = None
        for k in rng.permutation(len(opts)):
            text, goals, scene = opts[int(k)]
            if invalid_reason(scene, goals) is not None:
                continue
            if rule not in FAMILIAR_VALID and requirement_change(tuple(spec.goals), base, goals, scene) < MIN_CHANGE:
                continue
            chosen = (text, goals, scene)
            break
        if chosen is None:
            continue
        text, goals, scene = chosen
        state = initial_state(scene, image_size, control_hz, physics_dt, cache)
        out.append(Episode(
            suite=suite, task=task, cell="probe", episode=i, counterfactual=True, instruction=text,
            cell_instruction=text, source_instruction=spec.instruction, goals=tuple(tuple(g) for g in goals),
            source_goals=tuple(tuple(g) for g in spec.goals), scene_json=scene.to_json(), init_state=state,
            image_size=int(image_size), control_hz=float(control_hz), physics_dt=float(physics_dt), seed=int(seed),
            info={"rule": rule, "familiar_valid": rule in FAMILIAR_VALID}))
    return out


def make_probe_suite(suite: str, tasks: Sequence[str], n: int, seed: int, **kw) -> list[Episode]:
    """Every probe rule of ``suite`` for every task, ``n`` episodes each (fewer where a rule
    does not apply to a layout; rules that apply nowhere give none)."""
    cache: dict = {}
    out = []
    for t in tasks:
        for rule in PROBE_RULES[suite]:
            out += make_probe_episodes(suite, t, rule, n, seed, env_cache=cache, **kw)
    if cache.get("env") is not None:
        cache["env"].close()
    return out


def probe_label_table(record_files, trained_tasks: dict[str, Sequence[str]] | None = None):
    """Choice labels (:func:`ectlab.eval.choice_labels.record_choices`) of probe rollouts, per model x
    suite x rule: the count of each label and the retrieval-like share (source + other-task
    retrieval) with its Wilson 95% interval; per model x suite also ``all`` rules and
    ``all_but_familiar_valid`` (without ``FAMILIAR_VALID``, the paper's 87% of 291)."""
    import pandas as pd

    from ..stats import wilson
    from .choice_labels import CHOICE_LABELS, record_choices
    from .rollout import read_records
    rows = []
    for p in record_files:
        rec = read_records(p)
        for r in rec.to_dict("records"):
            c = record_choices(r, (trained_tasks or {}).get(r["suite"]))
            rows.append({k: r[k] for k in ("arch", "method", "scale", "seed", "suite", "task", "rule")}
                        | {"label": c["choice_label"]})
    keys = ["arch", "method", "scale", "seed", "suite", "rule"]
    cols = keys + ["n"] + list(CHOICE_LABELS) + ["retrieval_like", "share", "lo", "hi"]
    if not rows:
        return pd.DataFrame(columns=cols)
    df = pd.DataFrame(rows)
    order = {r: i for rules in PROBE_RULES.values() for i, r in enumerate(rules)}

    def summarise(g, rule):
        counts = {lab: int((g.label == lab).sum()) for lab in CHOICE_LABELS}
        k = counts["source_retrieval"] + counts["other_task_retrieval"]
        pr, lo, hi = wilson(k, len(g))
        return {"rule": rule, "n": len(g), **counts, "retrieval_like": k, "share": round(pr, 4), "lo": round(lo, 4),
                "hi": round(hi, 4)}

    out = []
    for k, g in df.groupby(keys[:-1], sort=False):
        base = dict(zip(keys[:-1], k))
        for rule in sorted(g.rule.unique(), key=lambda r: order.get(r, 99)):
            out.append(base | summarise(g[g.rule == rule], rule))
        out.append(base | summarise(g, "all"))
        out.append(base | summarise(g[~g.rule.isin(FAMILIAR_VALID)], "all_but_familiar_valid"))
    return pd.DataFrame(out, columns=cols)
