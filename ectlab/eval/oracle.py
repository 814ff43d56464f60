"""The scripted oracle: parse the *delivered instruction text*, then run the expert.

The oracle never reads the episode's structured goals to act. It

1. parses the delivered text (:func:`parse_instruction`) into goal tuples: clauses are
   split at a conjunction ("and", "then", ",", "after that", ...) followed by a verb;
   each clause has a verb class (pick / place / open / push), object noun phrases and a
   destination phrase ("on/onto/on top of the plate", "in/into/inside the basket",
   "on (the) top of the cabinet", "in(to) the drawer" / "inside (it)", "to the center /
   middle of the table"); "it" refers to the object picked in the previous clause; "put
   both X and Y D" and "put X D1 and Y D2" give two goals;
2. resolves every noun phrase against the ground-truth poses of the reset scene
   (:func:`ectlab.eval.instruction_grammar.resolve_np`, spatial relations included);
3. runs :func:`ectlab.data.expert.run_expert` on those goals from the episode's initial state.

It *scores* with the episode's goal predicates at the terminal state, so a misread
instruction is a failure. Its success per suite and cell is the executability check of
the cells (paper App. B: a cell the oracle cannot solve is broken, not hard):
:func:`oracle_check`.
"""
from __future__ import annotations

import re
import time

import numpy as np

from ..data.expert import run_expert
from ..seeding import derive_seed
from ..sim.env import ManipulationEnv
from ..tasks.predicates import goal_status
from ..tasks.suites import SUITES, task_names
from . import instruction_grammar as lang
from .cells import CELLS, Episode, make_episodes

PICK_VERBS = {"pick", "grab", "take", "lift", "grasp", "get", "fetch", "collect"}
PLACE_VERBS = {"put", "place", "set", "move", "drop", "transfer", "lay", "deposit", "bring", "carry",
               "stow", "position"}
OPEN_VERBS = {"open", "pull"}
PUSH_VERBS = {"push", "slide", "shove", "nudge", "sweep"}
VERBS = PICK_VERBS | PLACE_VERBS | OPEN_VERBS | PUSH_VERBS
BOUNDARY = {",", "and", "then", "after", "that", "afterwards", "next", "finally", "first", "also", "now",
            "please"}
PARTICLES = {"up", "down", "please", "carefully", "gently", "over", "back", "then", "also", "now", "finally",
             "first"}
#: Destination phrases: (pattern, goal kind, fixture noun | region | "it" | "bare").
DEST_PATTERNS: tuple[tuple[str, str, str], ...] = (
    (r"(?:on top of|onto the top of|on the top of|to the top of|atop) the cabinet\b", "on", "cabinet"),
    (r"on(?:to)? the cabinet top\b", "on", "cabinet"),
    (r"(?:on top of|onto|upon|on) the plate\b", "on", "plate"),
    (r"(?:into|inside|in) the basket\b", "in", "basket"),
    (r"(?:into|inside|in) the (?:cabinet )?drawer(?: of the cabinet)?\b", "in", "drawer"),
    (r"(?:into|inside|in) it\b", "in", "it"),
    (r"inside$", "in", "bare"),
    (r"(?:to|toward|towards|into) the (?:center|centre|middle) of the table\b", "at", "table_center"),
    (r"to the table (?:center|centre)\b", "at", "table_center"),
    (r"to the front of the table\b", "at", "front"),
)
ORACLE_MAX_STEPS = 900


class ParseError(lang.InstructionError):
    """The oracle cannot read the instruction (the message quotes it)."""


def tokenize(text: str) -> list[str]:
    t = text.lower().replace("\u2019", "'")
    t = re.sub(r"'s\b", "", t)
    t = re.sub(r"[.;:!?]", " , ", t).replace(",", " , ")
    return t.split()


def split_clauses(tokens: list[str]) -> list[list[str]]:
    """Clauses start at a verb that opens the text or follows a conjunction token."""
    starts = [i for i, w in enumerate(tokens)
              if w in VERBS and (i == 0 or tokens[i - 1] in BOUNDARY)
              and not (w == "open" and i > 0 and tokens[i - 1] in VERBS)]
    if not starts or any(w not in BOUNDARY for w in tokens[:starts[0]]):
        raise ParseError(f"no verb opens the instruction {' '.join(tokens)!r}")
    out = []
    for k, s in enumerate(starts):
        e = starts[k + 1] if k + 1 < len(starts) else len(tokens)
        clause = tokens[s:e]
        while clause and clause[-1] in BOUNDARY:
            clause = clause[:-1]
        out.append(clause)
    return out


def find_destinations(text: str) -> list[tuple[int, int, str, str]]:
    """Non-overlapping destination phrases in a clause body: (start, end, kind, target)."""
    hits = []
    for pattern, kind, target in DEST_PATTERNS:
        for m in re.finditer(r"(?:^|(?<=\s))" + pattern, text):
            hits.append((m.start(), m.end(), kind, target))
    hits.sort(key=lambda h: (h[0], -(h[1] - h[0])))
    out, end = [], -1
    for h in hits:
        if h[0] >= end:
            out.append(h)
            end = h[1]
    return out


_OBJ_START = r"(?:the |a |an )?(?:(?:%s) )*(?:%s)\b" % ("|".join(lang.COLOR_WORDS), "|".join(lang.OBJECT_NOUNS))


def split_noun_phrases(text: str) -> list[str]:
    """'both the cube and the can' -> ['the cube', 'the can']; a 'between X and Y' clause
    and landmarks that are fixtures stay inside their phrase."""
    t = re.sub(r"^(?:both|and|,)\s+", "", text.strip())
    parts, last = [], 0
    for m in re.finditer(r"\s+and\s+(?=%s)" % _OBJ_START, t):
        left = t[last:m.start()]
        if re.search(r"\bbetween\b", left) and not re.search(r"\bbetween\b.*\band\b", left):
            continue
        parts.append(left)
        last = m.end()
    parts.append(t[last:])
    return [p.strip() for p in parts if p.strip()]


def parse_instruction(text: str, ents: dict[str, lang.Entity]) -> list[tuple]:
    """Goal tuples for an instruction, resolved in a layout (see the module docstring)."""
    try:
        return _parse(text, ents)
    except ParseError:
        raise
    except (lang.InstructionError, KeyError) as e:
        raise ParseError(f"cannot read {text!r}: {e}") from e


def _fixture_of(ents, noun: str) -> str:
    typ = lang.FIXTURE_NOUNS[noun]
    for e in ents.values():
        if e.kind == "fixture" and e.type == typ:
            return e.name
    raise ParseError(f"the scene has no {noun}")


def _parse(text: str, ents) -> list[tuple]:
    goals: list[tuple] = []
    pending: list[str] = []          # picked, not yet placed
    last_objs: list[str] = []
    opened: str | None = None
    for clause in split_clauses(tokenize(text)):
        verb, body = clause[0], [w for w in clause[1:] if w not in PARTICLES]
        open_particle = "open" in body
        body = [w for w in body if w != "open"]
        s = " ".join(body)
        dests = find_destinations(s)
        names_obj = any(w in lang.OBJECT_NOUNS for w in body)
        if not dests and ("drawer" in body or "cabinet" in body) and not names_obj and (
                verb in OPEN_VERBS or verb in PUSH_VERBS or open_particle):
            opened = _fixture_of(ents, "cabinet")
            goals.append(("open", opened))
            continue
        if not dests:
            if verb in PICK_VERBS:
                pending = [lang.resolve_np(p, ents).name for p in split_noun_phrases(s)]
                continue
            raise ParseError(f"no destination in clause {' '.join(clause)!r} of {text!r}")
        start = 0
        for d0, d1, kind, target in dests:
            np_text = s[start:d0].strip()
            start = d1
            np_text = re.sub(r"^(?:and|,)\s+", "", np_text)
            if np_text in ("", "it", "them"):
                objs = pending or last_objs
                if not objs:
                    raise ParseError(f"'{np_text or '(nothing)'}' refers to no object in {text!r}")
            else:
                objs = [lang.resolve_np(p, ents).name for p in split_noun_phrases(np_text)]
            pending = []
            if kind == "at":
                goals += [("at", o, target) for o in objs]
            else:
                if target in ("it", "bare", "drawer"):
                    fixture = opened or _fixture_of(ents, "cabinet")
                else:
                    fixture = _fixture_of(ents, target)
                goals += [(kind, o, fixture) for o in objs]
            last_objs = objs
    if pending:
        raise ParseError(f"{text!r} picks {pending} but never says where to put them")
    if not goals:
        raise ParseError(f"no goal in {text!r}")
    return goals


# ----------------------------------------------------------------------------- running
def run_oracle(episode: Episode, env: ManipulationEnv | None = None, noise: float = 0.0,
               max_steps: int = ORACLE_MAX_STEPS) -> dict:
    """Parse ``episode.instruction`` and run the expert from the episode's initial state.

    Returns dict(success (episode goals at the end), parsed (goal list or None), parse_error,
    parse_matches (parsed == episode goals), goal_status, steps).
    """
    own = env is None
    scene = episode.scene
    if own:
        env = ManipulationEnv(scene, episode.image_size, episode.control_hz, episode.physics_dt, render=False)
    elif not (env.scene == scene):
        env.set_scene(scene)
    try:
        env.reset()
        env.set_state(episode.init_state)
        try:
            parsed = parse_instruction(episode.instruction, lang.layout(scene, env))
            err = None
        except ParseError as e:
            parsed, err = None, str(e)
        steps = 0
        if parsed is not None:
            rng = np.random.default_rng(derive_seed(episode.seed, "oracle", episode.key))
            res = run_expert(env, parsed, rng, noise, max_steps=max_steps)
            steps = int(res["steps"])
        status = goal_status(env, episode.goals)
    finally:
        if own:
            env.close()
    return {"success": bool(parsed is not None and all(status)), "parsed": parsed, "parse_error": err,
            "parse_matches": parsed is not None and tuple(map(tuple, parsed)) == tuple(episode.goals),
            "goal_status": status, "steps": steps}


def oracle_check(suites=SUITES, cells=CELLS, n: int = 3, seed: int = 0, tasks: dict | None = None,
                 noise: float = 0.0, return_details: bool = False, image_size: int = 64,
                 max_steps: int = ORACLE_MAX_STEPS):
    """Oracle success per suite x cell over ``n`` episodes of every task (no rendering).

    ``tasks``: {suite: [task names]} to restrict (default: all ten). Returns a DataFrame
    (suite, cell, n, successes, rate), plus the per-episode details when ``return_details``.
    """
    import pandas as pd
    rows = []
    for suite in suites:
        names = (tasks or {}).get(suite) or task_names(suite)
        for task in names:
            cache: dict = {}
            for cell in cells:
                eps = make_episodes(suite, task, cell, n, seed, image_size=image_size, env_cache=cache)
                for ep in eps:
                    t0 = time.perf_counter()
                    env = cache["env"]
                    if not env.same_structure(ep.scene):
                        env = None
                    r = run_oracle(ep, env=env, noise=noise, max_steps=max_steps)
                    rows.append({"suite": suite, "task": task, "cell": cell, "episode": ep.episode,
                                 "instruction": ep.instruction, "goals": str(ep.goals),
                                 "parsed": str(r["parsed"]), "parse_error": r["parse_error"],
                                 "parse_matches": r["parse_matches"], "success": r["success"],
                                 "steps": r["steps"], "rule": ep.info.get("rule"),
                                 "seconds": round(time.perf_counter() - t0, 3)})
            if cache.get("env") is not None:
                cache["env"].close()
    details = pd.DataFrame(rows)
    summary = oracle_summary(details)
    return (summary, details) if return_details else summary


def oracle_summary(rows):
    """The one oracle summary (the workflow's ``oracle_check`` table and :func:`oracle_check`):
    per suite x cell, in the paper's order, the episodes ``n``, oracle ``successes``, episodes
    whose parse matched the goals (``parsed``) and ``rate`` = successes / n (4 decimals).
    ``rows``: per-episode dicts or a frame with suite, cell, success, parse_matches."""
    import pandas as pd
    df = pd.DataFrame(rows)
    order = {"spatial": 0, "object": 1, "goal": 2, "long": 3}
    cells = ["id", "sem", "obj", "swap", "task", "env"]
    out = (df.groupby(["suite", "cell"]).agg(n=("success", "size"), successes=("success", "sum"),
                                             parsed=("parse_matches", "sum"))
             .reset_index())
    out["rate"] = (out.successes / out.n).round(4)
    out = out.sort_values(["suite", "cell"], key=lambda c: c.map(order) if c.name == "suite"
                          else c.map({k: i for i, k in enumerate(cells)}))
    return out.reset_index(drop=True)


def main(argv=None) -> None:
    """``python -m ectlab.eval.oracle [--suites ..] [--cells ..] [--n 3] [--seed 0] --out CSV
    [--details CSV]``: the oracle check, suite x cell rates (and per-episode rows)."""
    import argparse
    ap = argparse.ArgumentParser(description="oracle check of the perturbation cells")
    ap.add_argument("--suites", nargs="*", default=list(SUITES))
    ap.add_argument("--cells", nargs="*", default=list(CELLS))
    ap.add_argument("--n", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", required=True)
    ap.add_argument("--details", default=None)
    a = ap.parse_args(argv)
    summary, details = oracle_check(a.suites, a.cells, n=a.n, seed=a.seed, return_details=True)
    from pathlib import Path
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    summary.to_csv(a.out, index=False)
    if a.details:
        details.to_csv(a.details, index=False)
    print(summary.pivot(index="suite", columns="cell", values="rate").to_string())


if __name__ == "__main__":
    main()
