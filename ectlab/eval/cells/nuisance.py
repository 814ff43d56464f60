"""The nuisance cells (the required action is unchanged): ``id`` (nothing), ``sem``
(a paraphrase from templates never used in training), ``obj`` (object appearance) and
``env`` (table, floor, light)."""
from __future__ import annotations

import re
from dataclasses import replace

import numpy as np

from ...sim import assets
from ...sim.scene import Environment, Scene
from ...tasks.validity import invalid_reason
from .. import instruction_grammar as lang
from .demonstrated import all_task_instructions
from .registry import CellError, Perturbed

SCALE_RANGE = (0.85, 1.15)
LIGHT_RANGE = (0.45, 1.1)


def apply_id(spec, base, rng) -> Perturbed:
    return Perturbed(base, spec.instruction, tuple(spec.goals), {"rule": "id"})


def apply_sem(spec, base, rng) -> Perturbed:
    nps = lang.noun_phrases(spec)
    banned = all_task_instructions()
    for _ in range(50):
        text = lang.render_instruction(spec.goals, nps, base, lang.SUITE_STYLE[spec.suite], rng)
        if text not in banned:
            return Perturbed(base, text, tuple(spec.goals), {"rule": "paraphrase"})
    raise CellError(f"{spec.name}: no paraphrase outside the training instructions")


def named_colour_types(instruction: str) -> set[str]:
    """Object types whose colour the instruction names ("black bowl" -> {"bowl"})."""
    out = set()
    for c in lang.COLOR_WORDS:
        for t in lang.OBJECT_NOUNS:
            if re.search(rf"\b{c} {t}\b", instruction):
                out.add(t)
    return out


def apply_obj(spec, base, rng) -> Perturbed:
    keep = named_colour_types(spec.instruction)
    colours = sorted(assets.COLORS)
    for attempt in range(30):
        shrink = 1.0 if attempt < 15 else 0.5      # later attempts draw smaller scale changes
        objs, looks = [], {}
        for o in base.objects:
            old = o.look
            lo, hi = SCALE_RANGE
            scale = float(rng.uniform(1.0 + (lo - 1.0) * shrink, 1.0 + (hi - 1.0) * shrink))
            if o.type in keep:
                color = old.color
                texture = str(rng.choice([t for t in assets.TEXTURES if t != "none"]))
            else:
                color = str(rng.choice([c for c in colours if c != old.color]))
                texture = str(rng.choice(assets.TEXTURES))
            app = assets.Appearance(color=color, scale=round(scale, 4), texture=texture)
            objs.append(replace(o, appearance=app))
            looks[o.name] = [app.color, app.scale, app.texture]
        scene = Scene(base.fixtures, tuple(objs), base.environment)
        if invalid_reason(scene, spec.goals) is None:
            return Perturbed(scene, spec.instruction, tuple(spec.goals),
                             {"rule": "appearance", "appearance": looks, "kept_colour": sorted(keep)})
    raise CellError(f"{spec.name}: no valid appearance change")


def apply_env(spec, base, rng) -> Perturbed:
    d = Environment()
    def colour(ref):
        for _ in range(100):
            c = rng.uniform(0.1, 0.9, 3)
            if np.linalg.norm(c - np.asarray(ref)) >= 0.3:
                return tuple(round(float(v), 4) for v in c)
        return tuple(float(v) for v in (1 - np.asarray(ref)))
    light = float(rng.uniform(*LIGHT_RANGE))
    if abs(light - d.light_intensity) < 0.12:
        light = d.light_intensity + (0.2 if light < d.light_intensity else -0.2)
    env = Environment(table_color=colour(d.table_color), floor_color=colour(d.floor_color),
                      light_intensity=round(light, 4))
    scene = Scene(base.fixtures, base.objects, env)
    return Perturbed(scene, spec.instruction, tuple(spec.goals),
                     {"rule": "environment", "table_color": list(env.table_color),
                      "floor_color": list(env.floor_color), "light_intensity": env.light_intensity})
