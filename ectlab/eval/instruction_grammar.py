"""The instruction language of the task set, shared by the cells and the oracle.

Three parts:

1. **Rendering** goal tuples as text. ``render_instruction(goals, nps, scene, style)``
   with ``rng=None`` gives the *training* wording of a suite's pattern (it reproduces all
   40 task instructions exactly, tested); with a generator it gives a *paraphrase*
   built from templates that never occur in training (the ``sem`` cell).
   Styles: ``"pick_place"`` (Spatial, Object: "pick up X and place it D"),
   ``"goal"`` (Goal: "put X D", "open the drawer of the cabinet", "push X to ..."),
   ``"long"`` (Long: two stages, "put both X and Y D", "open the drawer and put X inside",
   "put X D1 and Y D2", "push X to ... and put Y D").
2. **Noun phrases**: "the cube", "the white mug", "the black bowl next to the plate".
   :func:`resolve_np` finds the object or fixture a phrase names in a layout of
   ground-truth positions, resolving spatial relations.
3. **Relation semantics** (object-relative, like LIBERO's): candidates are scored and the
   lowest score wins; ``margin`` is the gap to the runner-up.

   =============================================  ==========================================
   cue                                            score of a candidate at c (lower wins)
   =============================================  ==========================================
   next to / beside / near / closest to / by L    |c - L|
   farthest / furthest from L                     -|c - L|
   in front of L                                  lateral offset from L's front axis (+1 m
                                                  if not in front); a cabinet's front is
                                                  the side its drawer opens to, anything
                                                  else faces the robot (-x)
   behind L                                       the same with the axis reversed
   at / in the center (middle) of the table       |c - (0, 0)|
   between L1 and L2                              |c - (L1 + L2) / 2|
   =============================================  ==========================================
"""
from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from ..sim import assets
from ..sim.scene import Scene

OBJECT_NOUNS = tuple(assets.OBJECT_TYPES)
FIXTURE_NOUNS = {"plate": "plate", "basket": "basket", "cabinet": "cabinet", "drawer": "cabinet"}
COLOR_WORDS = tuple(assets.COLORS)
STYLES = ("pick_place", "goal", "long")
SUITE_STYLE = {"spatial": "pick_place", "object": "pick_place", "goal": "goal", "long": "long"}

# ----------------------------------------------------------------------------- destinations
#: Training wording of a destination, keyed by (goal kind, fixture type or region).
TRAIN_DEST = {
    ("on", "plate"): "on the plate", ("in", "basket"): "in the basket",
    ("on", "cabinet"): "on top of the cabinet", ("in", "cabinet"): "in the drawer",
    ("at", "table_center"): "to the center of the table", ("at", "front"): "to the front of the table",
}
#: Paraphrased destinations (the ``sem`` cell draws one per clause).
PARA_DEST = {
    ("on", "plate"): ("onto the plate", "on top of the plate", "on the plate"),
    ("in", "basket"): ("into the basket", "inside the basket", "in the basket"),
    ("on", "cabinet"): ("onto the top of the cabinet", "on the top of the cabinet", "on top of the cabinet"),
    ("in", "cabinet"): ("into the drawer", "inside the drawer", "in the drawer"),
    ("at", "table_center"): ("to the middle of the table", "to the center of the table"),
    ("at", "front"): ("to the front of the table",),
}

# ----------------------------------------------------------------------------- templates
# Training wording (reproduces the task set's instructions).
TRAIN_PICK_PLACE = "pick up {np} and place it {dest}"
TRAIN_PUT = "put {np} {dest}"
TRAIN_PUSH = "push {np} {dest}"
TRAIN_OPEN_GOAL = "open the drawer of the cabinet"
TRAIN_OPEN_LONG = "open the drawer"

# Paraphrase templates: none of these wordings occurs in any training instruction.
PARA_PICK_PLACE = (
    "grab {np_that} and put it {dest}",
    "take {np_that} and set it {dest}",
    "lift {np_that} and put it down {dest}",
    "get {np_that} and lay it {dest}",
    "move {np_that} {dest}",
    "place {np_that} {dest}",
)
PARA_PUT = ("place {np} {dest}", "set {np} {dest}", "move {np} {dest}", "transfer {np} {dest}")
PARA_PUSH = ("slide {np} {dest}", "shove {np} {dest}", "nudge {np} {dest}")
PARA_OPEN = ("pull the drawer of the cabinet open", "pull open the cabinet drawer",
             "slide the cabinet drawer open", "open up the drawer of the cabinet")
PARA_BOTH = ("place {a} and {b} {dest}", "move both {a} and {b} {dest}")
PARA_OPEN_INSIDE = ("{open}, then place {x} inside it", "{open} and put {x} in the drawer",
                    "{open} and then drop {x} into it")
PARA_JOIN = ("{c1}, then {c2}", "{c1} and then {c2}", "first {c1}, then {c2}", "{c1}, and after that {c2}")


class InstructionError(ValueError):
    """Goals that the instruction language cannot express, or text it cannot read."""


def dest_key(goal: tuple, scene: Scene) -> tuple[str, str]:
    """(kind, fixture type | region) of a placement / push goal."""
    kind = goal[0]
    if kind == "at":
        return ("at", goal[2])
    if kind in ("on", "in"):
        return (kind, scene.fixture(goal[2]).type)
    raise InstructionError(f"goal {goal!r} has no destination")


def _pick(rng, options):
    return options[int(rng.integers(len(options)))]


def _dest(goal, scene, rng) -> str:
    key = dest_key(goal, scene)
    table = TRAIN_DEST if rng is None else None
    if table is not None:
        if key not in table:
            raise InstructionError(f"no wording for destination {key}")
        return table[key]
    return _pick(rng, PARA_DEST[key])


def _that(np_text: str) -> str:
    """'the black bowl next to the plate' -> 'the black bowl that is next to the plate'."""
    toks = np_text.split()
    for i, t in enumerate(toks):
        if t in OBJECT_NOUNS:
            if i + 1 < len(toks):
                return " ".join(toks[:i + 1] + ["that", "is"] + toks[i + 1:])
            return np_text
    return np_text


def _clause(goal, nps, scene, rng, long_open: bool = False) -> str:
    kind = goal[0]
    if kind == "open":
        if rng is None:
            return TRAIN_OPEN_LONG if long_open else TRAIN_OPEN_GOAL
        return _pick(rng, PARA_OPEN)
    np_ = nps[goal[1]]
    if kind == "at":
        return (TRAIN_PUSH if rng is None else _pick(rng, PARA_PUSH)).format(np=np_, dest=_dest(goal, scene, rng))
    return (TRAIN_PUT if rng is None else _pick(rng, PARA_PUT)).format(np=np_, dest=_dest(goal, scene, rng))


def render_instruction(goals, nps: dict[str, str], scene: Scene, style: str,
                       rng: np.random.Generator | None = None) -> str:
    """Text for ``goals`` in a suite's ``style``; training wording if ``rng`` is None, else a paraphrase.

    ``nps`` maps object names to noun phrases (see :func:`noun_phrases`).
    """
    goals = [tuple(g) for g in goals]
    if style not in STYLES:
        raise InstructionError(f"unknown style {style!r}; known: {STYLES}")
    if style == "pick_place":
        if len(goals) != 1 or goals[0][0] not in ("on", "in"):
            raise InstructionError(f"pick_place style needs one on/in goal, got {goals}")
        g = goals[0]
        if rng is None:
            return TRAIN_PICK_PLACE.format(np=nps[g[1]], dest=_dest(g, scene, None))
        return _pick(rng, PARA_PICK_PLACE).format(np_that=_that(nps[g[1]]), dest=_dest(g, scene, rng))
    if style == "goal":
        if len(goals) != 1:
            raise InstructionError(f"goal style needs one goal, got {goals}")
        return _clause(goals[0], nps, scene, rng)
    # long: two stages
    if len(goals) != 2:
        raise InstructionError(f"long style needs two goals, got {goals}")
    g1, g2 = goals
    if (g1[0] == g2[0] == "in" and g1[2] == g2[2]):                      # both into one container
        dest = _dest(g1, scene, rng)
        if rng is None:
            return f"put both {nps[g1[1]]} and {nps[g2[1]]} {dest}"
        form = int(rng.integers(len(PARA_BOTH) + 1))
        if form < len(PARA_BOTH):
            return PARA_BOTH[form].format(a=nps[g1[1]], b=nps[g2[1]], dest=dest)
        return _pick(rng, PARA_JOIN).format(c1=_clause(g1, nps, scene, rng), c2=_clause(g2, nps, scene, rng))
    if g1[0] == "open" and g2[0] == "in" and g2[2] == g1[1]:             # open, then into the drawer
        if rng is None:
            return f"{TRAIN_OPEN_LONG} and put {nps[g2[1]]} inside"
        return _pick(rng, PARA_OPEN_INSIDE).format(open=_clause(g1, nps, scene, rng), x=nps[g2[1]])
    if rng is None:
        c1 = _clause(g1, nps, scene, None, long_open=True)
        if g1[0] in ("on", "in") and g2[0] in ("on", "in"):
            c2 = f"{nps[g2[1]]} {_dest(g2, scene, None)}"                 # verb ellipsis
        else:
            c2 = _clause(g2, nps, scene, None, long_open=True)
        return f"{c1} and {c2}"
    return _pick(rng, PARA_JOIN).format(c1=_clause(g1, nps, scene, rng), c2=_clause(g2, nps, scene, rng))


# ----------------------------------------------------------------------------- noun phrases
_SPATIAL_RE = re.compile(r"^pick up the black bowl (?P<rel>.+) and place it on the plate$")


def spatial_relation(instruction: str) -> str:
    """The location clause of a Spatial training instruction ("next to the plate")."""
    m = _SPATIAL_RE.match(instruction.strip())
    if not m:
        raise InstructionError(f"not a Spatial instruction: {instruction!r}")
    return m.group("rel")


def noun_phrases(spec) -> dict[str, str]:
    """Noun phrase of every object of a task: 'the <type>', and for Spatial's referent
    bowl 'the black bowl <relation>' taken from the task's instruction."""
    out = {o.name: f"the {o.type}" for o in spec.objects}
    if spec.suite == "spatial":
        out[spec.goals[0][1]] = f"the black bowl {spatial_relation(spec.instruction)}"
    return out


# ----------------------------------------------------------------------------- layout
@dataclass(frozen=True)
class Entity:
    name: str
    kind: str          # "object" | "fixture"
    type: str
    color: str | None  # objects: look colour; fixtures: colour or None
    xy: tuple[float, float]
    yaw: float


def layout(scene: Scene, env=None) -> dict[str, Entity]:
    """Every fixture and object with its planar pose: the scene's, or the env's ground truth."""
    out: dict[str, Entity] = {}
    for f in scene.fixtures:
        xy = tuple(env.body_pos(f.name)[:2]) if env is not None else tuple(f.pos)
        out[f.name] = Entity(f.name, "fixture", f.type, f.color, (float(xy[0]), float(xy[1])), float(f.yaw))
    for o in scene.objects:
        if env is not None:
            p = env.body_pos(o.name)
            r = env.body_mat(o.name)
            xy, yaw = (float(p[0]), float(p[1])), float(np.arctan2(r[1, 0], r[0, 0]))
        else:
            xy, yaw = (float(o.pos[0]), float(o.pos[1])), float(o.yaw)
        out[o.name] = Entity(o.name, "object", o.type, o.look.color, xy, yaw)
    return out


def front_axis(e: Entity) -> np.ndarray:
    """Unit planar direction a landmark faces: a cabinet's drawer side, else towards the robot."""
    if e.type == "cabinet":
        return -np.array([np.cos(e.yaw), np.sin(e.yaw)])
    return np.array([-1.0, 0.0])


# ----------------------------------------------------------------------------- relations
_FILLER_NP = {"the", "a", "an", "that", "which", "is", "located", "sitting", "lying", "placed",
              "standing", "one", "positioned"}
RELATION_CUES: tuple[tuple[str, str], ...] = (
    (r"(?:at|in|on) the (?:center|centre|middle) of the table\b", "center"),
    (r"(?:at|in) the table (?:center|centre)\b", "center"),
    (r"(?:next to|beside|near to|near|close to|closest to|nearest to|nearest|by|adjacent to|alongside)\b", "near"),
    (r"(?:farthest|furthest|farther|further) (?:away )?from\b", "far"),
    (r"in front of\b", "front"),
    (r"(?:behind|in back of)\b", "behind"),
    (r"between\b", "between"),
)


def relation_scores(kind: str, cands: np.ndarray, landmarks: list[Entity]) -> np.ndarray:
    """Scores (lower wins) of candidate planar positions ``cands`` (N, 2) for a relation."""
    c = np.asarray(cands, dtype=float).reshape(-1, 2)
    if kind == "center":
        return np.linalg.norm(c, axis=1)
    if kind == "between":
        if len(landmarks) != 2:
            raise InstructionError("'between' needs two landmarks")
        mid = (np.asarray(landmarks[0].xy) + np.asarray(landmarks[1].xy)) / 2
        return np.linalg.norm(c - mid, axis=1)
    if len(landmarks) != 1:
        raise InstructionError(f"relation {kind!r} needs one landmark, got {len(landmarks)}")
    lm = landmarks[0]
    d = c - np.asarray(lm.xy)
    if kind == "near":
        return np.linalg.norm(d, axis=1)
    if kind == "far":
        return -np.linalg.norm(d, axis=1)
    if kind in ("front", "behind"):
        f = front_axis(lm) * (1.0 if kind == "front" else -1.0)
        along = d @ f
        perp = np.abs(d[:, 0] * f[1] - d[:, 1] * f[0])
        return perp + np.where(along > 0, 0.0, 1.0 + np.abs(along))
    raise InstructionError(f"unknown relation {kind!r}")


@dataclass(frozen=True)
class Resolution:
    name: str | None          # the entity (None: "the table")
    margin: float             # score gap to the runner-up (inf when unique)
    relation: str | None = None


def _np_tokens(text: str) -> list[str]:
    t = text.lower().replace("'s", "")
    return [w for w in re.split(r"[\s,]+", t) if w]


def resolve_np(text: str, ents: dict[str, Entity], exclude: tuple[str, ...] = ()) -> Resolution:
    """The entity a noun phrase names, e.g. 'the black bowl next to the plate', 'the basket'.

    Objects are matched by type noun (and colour word, if any, against the object's look);
    several matches are disambiguated by the phrase's relation. 'drawer' names the cabinet.
    """
    toks = [w for w in _np_tokens(text)]
    head = None
    for i, w in enumerate(toks):
        if w in OBJECT_NOUNS or w in FIXTURE_NOUNS or w == "table":
            head = i
            break
    if head is None:
        raise InstructionError(f"no object or fixture noun in {text!r}")
    noun = toks[head]
    if noun == "table":
        return Resolution(None, float("inf"))
    colors = [w for w in toks[:head] if w in COLOR_WORDS]
    rest = [w for w in toks[head + 1:]]
    while rest and rest[0] in _FILLER_NP:
        rest = rest[1:]
    if noun in FIXTURE_NOUNS:
        cands = [e for e in ents.values() if e.kind == "fixture" and e.type == FIXTURE_NOUNS[noun]]
    else:
        cands = [e for e in ents.values() if e.kind == "object" and e.type == noun]
    if colors:
        cands = [e for e in cands if e.color in colors]
    cands = [e for e in cands if e.name not in exclude]
    if not cands:
        raise InstructionError(f"nothing in the scene matches {text!r}")
    if not rest:
        if len(cands) == 1:
            return Resolution(cands[0].name, float("inf"))
        return Resolution(cands[0].name, 0.0)            # ambiguous: first match
    phrase = " ".join(rest)
    for pattern, kind in RELATION_CUES:
        m = re.match(pattern, phrase)
        if not m:
            continue
        tail = phrase[m.end():].strip()
        if kind == "center":
            lms = []
        elif kind == "between":
            parts = re.split(r"\band\b", tail, maxsplit=1)
            if len(parts) != 2:
                raise InstructionError(f"'between' needs two landmarks in {text!r}")
            lms = [ents[resolve_np(p, ents, exclude=tuple(c.name for c in cands)).name] for p in parts]
        else:
            lm = resolve_np(tail, ents, exclude=tuple(c.name for c in cands))
            if lm.name is None:                          # "next to the table": no information
                lms = []
                kind = "center"
            else:
                lms = [ents[lm.name]]
        scores = relation_scores(kind, np.array([c.xy for c in cands]), lms)
        order = np.argsort(scores, kind="stable")
        margin = float(scores[order[1]] - scores[order[0]]) if len(cands) > 1 else float("inf")
        return Resolution(cands[int(order[0])].name, margin, kind)
    if len(cands) == 1:
        return Resolution(cands[0].name, float("inf"))
    raise InstructionError(f"cannot read the location clause {phrase!r} of {text!r}")
