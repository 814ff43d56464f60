"""The position-generalization curve (issue 38, item 3): a *development* cell family.

For every training task, success with one item displaced by ``d`` in
:data:`DEFAULT_DISTANCES_CM` from its training position, everything else held:

``object``  the instruction's named object (the first goal's object; in Spatial the bowl the
            relation resolves to, :func:`ectlab.eval.cells.referent_goals`) is moved; fixtures
            and the other objects stay;
``place``   the place target (the first ``on`` / ``in`` goal's destination fixture: the plate,
            the basket, the cabinet) is moved; objects and the other fixtures stay.

The instruction and the goals are the training task's own (as in the ``id`` cell). Not
applicable (:func:`named_item`, recorded as such in the table, never as a number): the
object family for a task whose goals name no movable object (Goal's "open the drawer"),
the place family for one without a destination fixture (an ``open`` or a push to a table
region).

Episodes. Episode ``i`` of every distance and both families starts from the *same* base
scene as episode ``i`` of the ``id`` cell (:func:`ectlab.eval.cells.base_scene`: the task's
nominal layout plus the layout noise), so ``d = 0`` *is* the ID distribution, and the
curve is paired across distances. For ``d > 0`` a direction is drawn per episode
(``derive_seed(seed, "posgen", suite, task, target, i, retry)``; its first draw is the
same for every distance, so where valid the distances of one episode lie on one ray) and
the item moved by ``d`` along it. A displaced scene must pass the check every cell passes
(:func:`ectlab.tasks.validity.invalid_reason` with the task's goals) and, in Spatial, the
relation must still pick the goal's bowl by at least the Swap cell's
:data:`~ectlab.eval.cells.SPATIAL_MARGIN`; otherwise the direction is redrawn (up to
:data:`DIRECTION_TRIES`), then the base scene with a retry index (as the cells do, up to
:data:`~ectlab.eval.cells.MAX_RETRIES`), and as a last resort the largest valid
displacement below ``d`` on the first base (``info["fallback"]``). ``info`` records the
moved item, the nominal and the achieved displacement (cm), the direction, the tries and
the retry.

Stored like every cell (:func:`ectlab.eval.cells.save_episodes`): one file per suite and
family, ``results/episodes/<suite>/posgen_<target>.hdf5``, episode cell
``posgen_<target>_<d>`` (``d`` in cm, :func:`cell_name`), so the standard rollout
(:func:`ectlab.eval.pipeline.evaluate_model`) writes ordinary records and the table reads
the distance back from the cell (:func:`parse_cell`).

Evaluating any model directory (e.g. one trained outside the grid) on the curve::

    .venv/bin/python -m ectlab.eval.posgen evaluate --model-dir results/models/prefix/standard/s100/seed0 \\
        --episodes results/episodes/spatial/posgen_object.hdf5 results/episodes/spatial/posgen_place.hdf5 \\
        --out results/posgen_extra/mymodel/spatial.parquet --table results/posgen_extra/mymodel/curve.csv

or from Python :func:`evaluate_model` (rollout settings from ``config/config.yaml``'s
``eval`` section unless given). The episode files come from the workflow
(``snakemake posgen_episodes_all`` builds them for the configured suites) or from
``python -m ectlab.eval.posgen episodes --suite goal --out results/episodes/goal/posgen_object.hdf5 --target object``.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..seeding import derive_seed
from ..sim.scene import Scene
from ..tasks.spec import TaskSpec
from ..tasks.suites import get_task, task_names
from ..tasks.validity import invalid_reason, with_pos
from .cells.episode import Episode
from .cells.generation import MAX_RETRIES, base_scene, initial_state
from .cells.swap import SPATIAL_MARGIN, referent_goals

TARGETS = ("object", "place")
DEFAULT_DISTANCES_CM = (0, 2, 4, 8, 12, 16)
DIRECTION_TRIES = 48          # directions drawn per base scene before the base is redrawn
FALLBACK_DIRECTIONS = 72      # evenly spaced directions of the last-resort sweep
CELL_PREFIX = "posgen_"
RECORD_COLUMNS = ["suite", "arch", "method", "scale", "target", "distance_cm", "status", "k", "n", "success",
                  "lo", "hi", "n_seeds", "per_seed", "achieved_cm", "fallbacks", "half_distance_cm", "half_note",
                  "half_distance_per_seed", "tasks", "not_applicable"]


# ----------------------------------------------------------------------------- the family
def cell_name(target: str, d_cm: float) -> str:
    """The episode cell of a family and distance, e.g. ``posgen_object_8``."""
    if target not in TARGETS:
        raise ValueError(f"unknown posgen target {target!r}; known: {TARGETS}")
    return f"{CELL_PREFIX}{target}_{float(d_cm):g}"


def parse_cell(cell: str) -> tuple[str, float] | None:
    """``(target, d_cm)`` of a posgen cell name, None for any other cell."""
    if not str(cell).startswith(CELL_PREFIX):
        return None
    target, _, d = str(cell)[len(CELL_PREFIX):].rpartition("_")
    if target not in TARGETS:
        return None
    return target, float(d)


def named_item(spec: TaskSpec, target: str) -> tuple[str | None, str]:
    """The item ``target`` moves in ``spec`` and why: ``(name, "")``, or ``(None, reason)``
    when the family does not apply to the task."""
    if target == "object":
        for g in spec.goals:
            if g[0] in ("on", "in", "at"):
                return g[1], ""
        return None, "no movable named object (the goal opens a fixture)"
    if target == "place":
        for g in spec.goals:
            if g[0] in ("on", "in"):
                return g[2], ""
        if any(g[0] == "at" for g in spec.goals):
            return None, "the target is a table region, not a fixture"
        return None, "no place target (the goal opens a fixture)"
    raise ValueError(f"unknown posgen target {target!r}; known: {TARGETS}")


def applicable_tasks(suite: str, tasks, target: str) -> list[str]:
    return [t for t in tasks if named_item(get_task(suite, t), target)[0] is not None]


def _pos(scene: Scene, name: str) -> tuple[float, float]:
    for x in (*scene.fixtures, *scene.objects):
        if x.name == name:
            return tuple(float(v) for v in x.pos)
    raise KeyError(name)


def displacement_problem(spec: TaskSpec, scene: Scene) -> str | None:
    """Why a displaced scene is not a valid posgen scene (None when valid): the cells'
    validity check with the task's goals, and in Spatial the relation must still pick the
    goal's bowl by at least ``SPATIAL_MARGIN`` (so the instruction keeps meaning it)."""
    why = invalid_reason(scene, spec.goals)
    if why:
        return why
    if spec.suite == "spatial":
        goals, margin = referent_goals(spec, scene)
        if goals[0][1] != spec.goals[0][1]:
            return f"the relation now picks {goals[0][1]}, not {spec.goals[0][1]}"
        if margin < SPATIAL_MARGIN:
            return f"relation ambiguous (margin {margin:.3f} m)"
    return None


def displace(spec: TaskSpec, base: Scene, item: str, d_cm: float, rng: np.random.Generator,
             tries: int = DIRECTION_TRIES) -> tuple[Scene, dict] | None:
    """``base`` with ``item`` moved ``d_cm`` along a direction drawn from ``rng``, redrawn
    while :func:`displacement_problem` rejects the scene; None after ``tries`` directions."""
    p0 = np.asarray(_pos(base, item))
    if d_cm == 0:
        return base, {"direction_rad": None, "direction_tries": 0}
    for k in range(tries):
        theta = float(rng.uniform(0.0, 2 * math.pi))
        p = p0 + d_cm / 100.0 * np.array([math.cos(theta), math.sin(theta)])
        scene = with_pos(base, {item: (float(p[0]), float(p[1]))})
        if displacement_problem(spec, scene) is None:
            return scene, {"direction_rad": theta, "direction_tries": k + 1}
    return None


def _fallback(spec: TaskSpec, base: Scene, item: str, d_cm: float) -> tuple[Scene, dict]:
    """The largest valid displacement below ``d_cm`` (1 mm steps, evenly spaced directions)."""
    p0 = np.asarray(_pos(base, item))
    for dd in np.arange(d_cm, 0.0, -0.1):
        for j in range(FALLBACK_DIRECTIONS):
            theta = 2 * math.pi * j / FALLBACK_DIRECTIONS
            p = p0 + dd / 100.0 * np.array([math.cos(theta), math.sin(theta)])
            scene = with_pos(base, {item: (float(p[0]), float(p[1]))})
            if displacement_problem(spec, scene) is None:
                return scene, {"direction_rad": theta, "direction_tries": None}
    return base, {"direction_rad": None, "direction_tries": None}


def posgen_scene(spec: TaskSpec, target: str, d_cm: float, seed: int, index: int) -> tuple[Scene, dict]:
    """The displaced scene of episode ``index`` at ``d_cm`` and its ``info`` (see the module
    docstring for the draws, the redraws and the fallback)."""
    item, why = named_item(spec, target)
    if item is None:
        raise ValueError(f"{spec.suite}/{spec.name}: posgen {target} does not apply ({why})")
    out = None
    for retry in range(MAX_RETRIES if d_cm else 1):
        base = base_scene(spec, seed, index, retry)
        parts = (seed, "posgen", spec.suite, spec.name, target, index) + ((retry,) if retry else ())
        out = displace(spec, base, item, d_cm, np.random.default_rng(derive_seed(*parts)))
        if out is not None:
            break
    fallback = out is None
    if fallback:
        retry = 0
        base = base_scene(spec, seed, index, 0)
        out = _fallback(spec, base, item, d_cm)
    scene, info = out
    achieved = float(np.hypot(*np.subtract(_pos(scene, item), _pos(base, item)))) * 100.0
    return scene, {"rule": f"{CELL_PREFIX}{target}", "target": target, "moved": item, "distance_cm": float(d_cm),
                   "achieved_cm": round(achieved, 4), "retry": retry, "fallback": fallback,
                   "base_pos": list(_pos(base, item)), "pos": list(_pos(scene, item)), **info}


def make_posgen_episodes(suite: str, task: str, target: str, distances_cm, n: int, seed: int,
                         image_size: int = 64, control_hz: float = 20.0, physics_dt: float = 0.002,
                         env_cache: dict | None = None) -> list[Episode]:
    """Episodes ``0 .. n-1`` of every distance of one task and family (the instruction and
    goals are the task's own; see the module docstring)."""
    spec = get_task(suite, task)
    cache = env_cache if env_cache is not None else {}
    out = []
    for d in distances_cm:
        for i in range(n):
            scene, info = posgen_scene(spec, target, d, seed, i)
            state = initial_state(scene, image_size, control_hz, physics_dt, cache)
            out.append(Episode(
                suite=suite, task=task, cell=cell_name(target, d), episode=i,
                counterfactual=bool(info["achieved_cm"] > 0), instruction=spec.instruction,
                cell_instruction=spec.instruction, source_instruction=spec.instruction,
                goals=tuple(tuple(g) for g in spec.goals), source_goals=tuple(tuple(g) for g in spec.goals),
                scene_json=scene.to_json(), init_state=state, image_size=int(image_size),
                control_hz=float(control_hz), physics_dt=float(physics_dt), seed=int(seed), protocol="fixed",
                info=info))
    return out


def make_posgen_suite(suite: str, target: str, tasks, distances_cm=DEFAULT_DISTANCES_CM, n: int = 2,
                      seed: int = 0, **kw) -> list[Episode]:
    """Every applicable task of ``tasks`` (default: the suite's) for one family."""
    cache: dict = {}
    out = []
    for t in applicable_tasks(suite, list(tasks) if tasks is not None else task_names(suite), target):
        out += make_posgen_episodes(suite, t, target, distances_cm, n, seed, env_cache=cache, **kw)
    return out


# ----------------------------------------------------------------------------- evaluation
def evaluate_model(model_dir, episodes_paths, out_path, *, embeddings="results/language/embeddings.npz",
                   model_info: dict | None = None, config: str | dict | None = "config/config.yaml",
                   seed: int | None = None, **rollout) -> dict:
    """Roll out the checkpoint ``<model_dir>/policy.pt`` (or ``model_dir`` itself, a
    ``.pt`` file) on stored posgen episodes and write ordinary evaluation records to
    ``out_path`` (parquet), with the same rollout as rule ``evaluate``
    (:func:`ectlab.eval.pipeline.evaluate_model`).

    ``embeddings``: the instruction embedding table (``results/language/embeddings.npz``
    holds every training instruction, the only ones posgen delivers). Rollout settings
    (``n_envs``, ``n_exec``, ``settle_steps``, ``terminate_on_success``, ``horizon``,
    ``torch_threads``) come from ``config``'s ``eval`` section (a path or a dict; None: the
    schema defaults) unless given as keywords; ``seed`` defaults to the config's ``seed``.
    ``model_info`` (arch, method, scale, seed) labels the records; by default it is read
    from a ``results/models/<arch>/<method>/s<scale>/seed<seed>`` path, else the
    directory's name is the ``method``. Then :func:`position_curve_table` on the records
    gives the curve::

        from ectlab.eval.posgen import evaluate_model, position_curve_table
        evaluate_model("my_models/run3", ["results/episodes/goal/posgen_object.hdf5",
                       "results/episodes/goal/posgen_place.hdf5"], "my_models/run3/posgen_goal.parquet")
        print(position_curve_table(["my_models/run3/posgen_goal.parquet"]))
    """
    from ..config import load_config, validate_config
    from .pipeline import evaluate_model as _evaluate
    if config is None:
        cfg = validate_config({})
    elif isinstance(config, dict):
        cfg = validate_config(dict(config))
    else:
        cfg = load_config(config)
    ev = cfg["eval"]
    keys = ("n_envs", "n_exec", "settle_steps", "terminate_on_success", "horizon", "torch_threads")
    settings = {k: ev[k] for k in keys}
    unknown = set(rollout) - set(keys)
    if unknown:
        raise TypeError(f"unknown rollout setting(s) {sorted(unknown)}; known: {keys}")
    settings.update(rollout)
    p = Path(model_dir)
    policy = p if p.suffix == ".pt" else p / "policy.pt"
    if model_info is None:
        model_info = _model_info(policy.parent)
    if isinstance(episodes_paths, (str, Path)):
        episodes_paths = [episodes_paths]
    return _evaluate(policy_path=str(policy), episode_files=[str(e) for e in episodes_paths],
                     embeddings=embeddings, out_path=str(out_path), model_info=dict(model_info),
                     seed=int(cfg["seed"] if seed is None else seed), **settings)


def _model_info(d: Path) -> dict:
    parts = d.resolve().parts
    if len(parts) >= 4 and parts[-2].startswith("s") and parts[-2][1:].isdigit() and parts[-1].startswith("seed") \
            and parts[-1][4:].isdigit():
        return {"arch": parts[-4], "method": parts[-3], "scale": int(parts[-2][1:]), "seed": int(parts[-1][4:])}
    return {"arch": None, "method": d.name, "scale": None, "seed": 0}


# ----------------------------------------------------------------------------- the table
def half_distance(distances, rates) -> tuple[float, str]:
    """The distance at which success first falls to half of its ``d = 0`` value: linear
    interpolation between the two measured distances around the first one at or below
    half. ``(nan, "not reached")`` when it never does, ``(nan, "undefined: 0 at d = 0")``
    when success at ``d = 0`` is 0 (or missing)."""
    pts = sorted((float(d), float(r)) for d, r in zip(distances, rates) if r is not None and not math.isnan(r))
    if not pts or pts[0][0] != 0.0:
        return float("nan"), "undefined: no d = 0"
    s0 = pts[0][1]
    if s0 <= 0:
        return float("nan"), "undefined: 0 at d = 0"
    half = s0 / 2.0
    for (d0, r0), (d1, r1) in zip(pts, pts[1:]):
        if r1 <= half:
            return d0 + (r0 - half) / (r0 - r1) * (d1 - d0), ""
    return float("nan"), "not reached"


def _achieved(episode_files) -> dict:
    """(suite, target, distance) -> (mean achieved cm, fallbacks) over stored episodes."""
    from .cells.storage import load_episodes
    acc: dict = {}
    for p in episode_files or ():
        for e in load_episodes(p):
            parsed = parse_cell(e.cell)
            if parsed is None:
                continue
            acc.setdefault((e.suite, parsed[0], parsed[1]), []).append(
                (float(e.info.get("achieved_cm", parsed[1])), bool(e.info.get("fallback", False))))
    return {k: (float(np.mean([a for a, _ in v])), int(sum(f for _, f in v))) for k, v in acc.items()}


def position_curve_table(record_files, episode_files=(), trained_tasks: dict | None = None,
                         alpha: float = 0.05):
    """Success per (suite, arch, method, scale, target, distance) pooled over seeds and
    tasks with ``1 - alpha`` Wilson intervals, the per-seed rates, the mean achieved
    displacement and fallbacks of the stored episodes (``episode_files``), and the
    halving distance (:func:`half_distance`) pooled and per seed. ``trained_tasks``
    (suite -> tasks) adds the tasks a family does not apply to (column ``not_applicable``)
    and a ``status = not applicable`` row for a suite and family with none."""
    import pandas as pd

    from ..stats import wilson
    from .rollout import read_records
    frames = [read_records(p) for p in record_files]
    frames = [f for f in frames if len(f)]
    df = pd.concat(frames, ignore_index=True) if frames else pd.DataFrame(
        columns=["suite", "arch", "method", "scale", "seed", "cell", "task", "success"])
    parsed = [parse_cell(c) for c in df.cell] if len(df) else []
    df = df.assign(target=[p[0] if p else None for p in parsed], distance_cm=[p[1] if p else None for p in parsed])
    df = df[df.target.notna()]
    achieved = _achieved(episode_files)
    trained_tasks = trained_tasks or {}

    def na_note(suite, target):
        out = []
        for t in trained_tasks.get(suite, []):
            item, why = named_item(get_task(suite, t), target)
            if item is None:
                out.append(f"{t}: {why}")
        return "; ".join(out)

    rows = []
    keys = ["suite", "arch", "method", "scale"]
    for (suite, arch, method, scale), m in df.groupby(keys, sort=False, dropna=False):   # a model outside
        for target in TARGETS:                                                          # the grid: arch None
            g = m[m.target == target]
            tasks = trained_tasks.get(suite) or sorted(set(m.task))
            if not len(g):
                if not applicable_tasks(suite, tasks, target):
                    rows.append({"suite": suite, "arch": arch, "method": method, "scale": scale, "target": target,
                                 "distance_cm": float("nan"), "status": "not applicable",
                                 "not_applicable": na_note(suite, target) or "no applicable task", "tasks": ""})
                continue
            dists = sorted(set(g.distance_cm))
            seeds = sorted(set(g.seed))
            pooled = {d: g[g.distance_cm == d].success.mean() for d in dists}
            hd, note = half_distance(dists, [pooled[d] for d in dists])
            per_seed_half = []
            for s in seeds:
                gs = g[g.seed == s]
                ds = sorted(set(gs.distance_cm))
                h, n_ = half_distance(ds, [gs[gs.distance_cm == d].success.mean() for d in ds])
                per_seed_half.append(f"{s}:{h:.2f}" if not math.isnan(h) else f"{s}:{n_ or 'nan'}")
            for d in dists:
                gd = g[g.distance_cm == d]
                k, n = int(gd.success.sum()), len(gd)
                p, lo, hi = wilson(k, n, alpha=alpha)
                per_seed = " ".join(f"{s}:{gd[gd.seed == s].success.mean():.3f}" for s in seeds
                                    if (gd.seed == s).any())
                ach, fb = achieved.get((suite, target, float(d)), (float("nan"), 0))
                rows.append({"suite": suite, "arch": arch, "method": method, "scale": scale, "target": target,
                             "distance_cm": float(d), "status": "measured", "k": k, "n": n, "success": round(p, 4),
                             "lo": round(lo, 4), "hi": round(hi, 4), "n_seeds": len(set(gd.seed)),
                             "per_seed": per_seed, "achieved_cm": round(ach, 3), "fallbacks": fb,
                             "half_distance_cm": round(hd, 3) if not math.isnan(hd) else float("nan"),
                             "half_note": note, "half_distance_per_seed": " ".join(per_seed_half),
                             "tasks": " ".join(sorted(set(g.task))), "not_applicable": na_note(suite, target)})
    out = pd.DataFrame(rows, columns=RECORD_COLUMNS)
    return out.sort_values(["suite", "arch", "method", "scale", "target", "distance_cm"], kind="stable",
                           na_position="last").reset_index(drop=True)


def position_curve_figure(table, out_path) -> Path:
    """Success against displacement, one line per (arch, method, scale), one panel per
    suite x family, Wilson error bars; a family that does not apply is a labelled empty panel."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    suites = list(dict.fromkeys(table.suite)) or ["(none)"]
    fig, axes = plt.subplots(len(suites), len(TARGETS), figsize=(4.2 * len(TARGETS), 3.2 * len(suites)),
                             squeeze=False, sharey=True)
    for r, suite in enumerate(suites):
        for c, target in enumerate(TARGETS):
            ax = axes[r][c]
            t = table[(table.suite == suite) & (table.target == target) & (table.status == "measured")]
            if not len(t):
                ax.text(0.5, 0.5, "not applicable", ha="center", va="center", transform=ax.transAxes)
            for (arch, method, scale), g in t.groupby(["arch", "method", "scale"], sort=False, dropna=False):
                g = g.sort_values("distance_cm")
                y = g.success.to_numpy(float)
                err = np.vstack([y - g.lo.to_numpy(float), g.hi.to_numpy(float) - y])
                ax.errorbar(g.distance_cm, y, yerr=err, marker="o", capsize=3, label=f"{arch} {method} s{scale}")
            ax.set_title(f"{suite}: {target} displaced")
            ax.set_xlabel("displacement (cm)")
            ax.set_ylim(-0.03, 1.03)
            if c == 0:
                ax.set_ylabel("success")
            if len(t):
                ax.legend(fontsize=7)
    fig.tight_layout()
    out = Path(out_path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=120)
    plt.close(fig)
    return out


def write_position_curve(record_files, episode_files, trained_tasks, csv, md, png, alpha: float = 0.05):
    """Rule ``posgen_table``: the table (csv, md) and the figure."""
    from ..report.table_writers import write_frame
    table = position_curve_table(record_files, episode_files, trained_tasks, alpha=alpha)
    write_frame(table, csv=csv, md=md)
    position_curve_figure(table, png)
    return table


# ----------------------------------------------------------------------------- command line
def main(argv=None) -> None:
    """``python -m ectlab.eval.posgen episodes ...`` writes one suite's family file;
    ``python -m ectlab.eval.posgen evaluate ...`` rolls out a model directory on episode
    files and (``--table``) writes the curve (see the module docstring)."""
    import argparse
    ap = argparse.ArgumentParser(prog="python -m ectlab.eval.posgen", description=__doc__.split("\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    e = sub.add_parser("episodes", help="write one suite x family episode file")
    e.add_argument("--suite", required=True)
    e.add_argument("--target", required=True, choices=TARGETS)
    e.add_argument("--out", required=True)
    e.add_argument("--tasks", nargs="*", default=None)
    e.add_argument("--distances", nargs="*", type=float, default=list(DEFAULT_DISTANCES_CM))
    e.add_argument("--n", type=int, default=2)
    e.add_argument("--seed", type=int, default=0)
    e.add_argument("--image-size", type=int, default=64)
    v = sub.add_parser("evaluate", help="roll out a model directory on posgen episodes")
    v.add_argument("--model-dir", required=True, help="folder with policy.pt (or the .pt file)")
    v.add_argument("--episodes", nargs="+", required=True)
    v.add_argument("--out", required=True, help="records (parquet)")
    v.add_argument("--embeddings", default="results/language/embeddings.npz")
    v.add_argument("--config", default="config/config.yaml")
    v.add_argument("--method", default=None, help="label of the records (default: from the path)")
    v.add_argument("--n-envs", type=int, default=None)
    v.add_argument("--table", default=None, help="also write the curve: a .csv (and .md beside it)")
    a = ap.parse_args(argv)
    if a.cmd == "episodes":
        from .cells.storage import save_episodes
        eps = make_posgen_suite(a.suite, a.target, a.tasks, a.distances, a.n, a.seed, image_size=a.image_size)
        print(save_episodes(a.out, eps), f"{len(eps)} episodes")
        return
    info = None
    if a.method:
        info = {**_model_info(Path(a.model_dir)), "method": a.method}
    kw = {"n_envs": a.n_envs} if a.n_envs else {}
    print(evaluate_model(a.model_dir, a.episodes, a.out, embeddings=a.embeddings, config=a.config,
                         model_info=info, **kw))
    if a.table:
        from ..report.table_writers import write_frame
        csv = Path(a.table)
        csv.parent.mkdir(parents=True, exist_ok=True)
        write_frame(position_curve_table([a.out], a.episodes), csv=str(csv), md=str(csv.with_suffix(".md")))


if __name__ == "__main__":
    main()
