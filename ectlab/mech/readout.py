"""Scene-matched readout of the executed task (paper Sec. 4, App. D.1, Figure kv_executed_task).

Queries.  Rollouts of one model on one suite whose behaviour label is
``other_task_retrieval`` (:mod:`ectlab.eval.labels`: the rollout carried out another
demonstrated task) and whose delivered instruction is a perturbed one, i.e. not the source
task's training instruction (the paper's ``q = (s_src, l_pert)``; with the source wording
the query would coincide with the source candidate).  When fewer than ``min_queries``
exist, the suite's Task-cell failures are added (``kind = "task_failure"``); the tables
say how many of each.

Executed task.  For an other-task retrieval with choice events, the trained task whose
slot-mapped choice the rollout made (the rule of :func:`ectlab.eval.choice_labels.choice_label`);
when several tasks share that choice (an object placed nowhere), the one whose
demonstrations are nearest the executed trajectory.  Otherwise (trajectory labels, Task-cell
failures) the task of the nearest demonstration.

Inputs (paper Eq. app_kv_scene_matched_inputs).  The query ``q = (s_src, l_pert)`` is the
rollout's first policy observation (the episode's initial state after the settle steps,
rebuilt in the simulator exactly as the rollout saw it) with the delivered instruction;
candidate ``x_c = (s_src, l_c)`` keeps that observation and takes the training instruction
of trained task c, one per trained task.

Representation (Eq. app_kv_representation).  ``final``: the flattened, L2-normalised
final-layer prefix K and V (prefix family) or the backbone feature sequence the action head
cross-attends to (cross family); cosine distance ``d = 1 - phi(x) . phi(y)``.  Robustness
variants (:data:`VARIANTS` and ``layer<l>``): ``layer<l>`` the K+V of encoder layer l alone,
``k_only`` the final layer's K, ``all_layers`` every layer's K+V, ``hidden`` the last hidden
state (:func:`ectlab.mech.cache.encode_states`).

Rank (Eq. app_kv_rank).  ``rank = 1 + #{c != exe : d(q, x_c) < d(q, x_exe)}`` (ties count
in the executed task's favour).  Measures: ``scene_matched`` (above), ``mixed_scene`` (the
control: candidate c's observation is drawn, seeded, from the stored episodes of *other*
scenes), ``tfidf`` (TF-IDF cosine distance between the delivered and the candidate
instruction texts, scikit-learn, no observation) and chance (1/C for rank 1, 3/C for top 3).
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Callable, Mapping, Sequence

import numpy as np
import torch

from ..seeding import derive_seed
from .cache import encode_states, observation_batch, policy_family, stack_observations

VARIANTS = ("final", "k_only", "all_layers", "hidden")
MEASURES = ("scene_matched", "mixed_scene", "tfidf")
QUERY_LABEL = "other_task_retrieval"


# ----------------------------------------------------------------------------- ranks
def executed_rank(dist: np.ndarray, target: Sequence[int]) -> np.ndarray:
    """Rank of each query's target among its candidates.

    ``dist``: (Q, C) distances of query q to candidate c; ``target``: (Q,) the executed
    candidate's column.  Returns (Q,) ints in 1..C: one plus the number of other candidates
    strictly closer than the target (Eq. app_kv_rank)."""
    d = np.asarray(dist, dtype=float)
    t = np.asarray(target, dtype=int)
    if d.ndim != 2 or t.shape != (d.shape[0],):
        raise ValueError(f"dist must be (Q, C) and target (Q,), got {d.shape} and {t.shape}")
    if len(t) and (t.min() < 0 or t.max() >= d.shape[1]):
        raise ValueError(f"target columns must lie in 0..{d.shape[1] - 1}")
    if np.isnan(d).any():
        raise ValueError("dist contains NaN")
    own = d[np.arange(len(t)), t][:, None]
    closer = d < own
    closer[np.arange(len(t)), t] = False
    return 1 + closer.sum(1).astype(int)


def cosine_distances(queries: np.ndarray, candidates: np.ndarray) -> np.ndarray:
    """(Q, F) and (C, F) feature rows -> (Q, C) cosine distances ``1 - cos``, float64."""
    q = np.asarray(queries, dtype=np.float64)
    c = np.asarray(candidates, dtype=np.float64)
    qn = q / np.maximum(np.linalg.norm(q, axis=1, keepdims=True), 1e-12)
    cn = c / np.maximum(np.linalg.norm(c, axis=1, keepdims=True), 1e-12)
    return 1.0 - qn @ cn.T


def tfidf_distances(queries: Sequence[str], candidates: Sequence[str]) -> np.ndarray:
    """TF-IDF cosine distance (Q, C) between instruction texts (the text-only baseline).

    The vectoriser (scikit-learn ``TfidfVectorizer``, default tokenisation, smoothed idf,
    L2-normalised rows) is fitted on the union of the query and candidate texts, so the
    idf weights reflect the vocabulary the comparison uses.  Texts sharing no word are at
    distance 1, identical texts at 0."""
    from sklearn.feature_extraction.text import TfidfVectorizer
    q, c = [str(t) for t in queries], [str(t) for t in candidates]
    if not q or not c:
        raise ValueError("tfidf_distances needs at least one query and one candidate")
    vec = TfidfVectorizer().fit(sorted(set(q) | set(c)))
    sim = (vec.transform(q) @ vec.transform(c).T).toarray()
    return np.clip(1.0 - sim, 0.0, 2.0)


def rank_summary(ranks: Sequence[int], n_candidates: int, alpha: float = 0.05) -> dict:
    """Rank-1 and top-3 counts and rates with Wilson ``1 - alpha`` intervals, and chance."""
    from ..stats import wilson
    r = np.asarray(ranks, dtype=int)
    n = len(r)
    out = {"n": n, "n_candidates": int(n_candidates), "mean_rank": float(r.mean()) if n else float("nan")}
    for name, k_top in (("rank1", 1), ("top3", 3)):
        k = int((r <= k_top).sum())
        p, lo, hi = wilson(k, n, alpha) if n else (float("nan"),) * 3
        out.update({f"{name}_k": k, name: p, f"{name}_lo": lo, f"{name}_hi": hi,
                    f"{name}_chance": min(k_top, n_candidates) / n_candidates})
    return out


# ----------------------------------------------------------------------------- representations
def variant_names(n_layers: int) -> tuple[str, ...]:
    """Every representation the readout reports for an encoder of ``n_layers`` layers."""
    return VARIANTS + tuple(f"layer{l}" for l in range(n_layers))


def _flat(*ts: torch.Tensor) -> np.ndarray:
    return torch.cat([t.reshape(t.shape[0], -1).double() for t in ts], 1).cpu().numpy()


@torch.no_grad()
def representations(policy, batch: dict) -> dict[str, np.ndarray]:
    """Every readout representation of ``batch`` (B rows) -> {name: (B, F) float64}, unnormalised
    (:func:`cosine_distances` normalises)."""
    st = encode_states(policy, batch)
    kv = st.layer_kv
    out = {"final": _flat(*kv[-1]) if policy_family(policy) == "prefix" else _flat(st.context),
           "k_only": _flat(kv[-1][0]),
           "all_layers": _flat(*[t for pair in kv for t in pair]),
           "hidden": _flat(st.hidden)}
    for l, (k, v) in enumerate(kv):
        out[f"layer{l}"] = _flat(k, v)
    return out


class ObservationCache:
    """First policy observations of episodes, rebuilt in the simulator (cached per key).

    The observation is what the rollout runner hands the policy at its first call: reset,
    the episode's initial state, ``settle_steps`` settle actions, render
    (:class:`ectlab.eval.rollout.EpisodeRunner`)."""

    def __init__(self, settle_steps: int, image_size: int | None = None):
        from ..eval.rollout import EpisodeRunner, RolloutConfig
        self.runner = EpisodeRunner(RolloutConfig(settle_steps=int(settle_steps), image_size=image_size, n_envs=1))
        self.store: dict[str, dict] = {}

    def get(self, ep) -> dict:
        if ep.key not in self.store:
            self.store[ep.key] = self.runner.start(ep, 1)
        return self.store[ep.key]

    def close(self) -> None:
        self.runner.close()


def lang_lookup(table: Mapping[str, np.ndarray]) -> Callable[[Sequence[str]], np.ndarray]:
    """{text: (384,)} -> ``f(texts) -> (n, 384)``; a missing text raises KeyError naming it."""
    def f(texts):
        missing = sorted({t for t in texts if t not in table})
        if missing:
            raise KeyError(f"instruction(s) missing from the embeddings table: {missing!r}")
        return np.stack([np.asarray(table[t], dtype=np.float32) for t in texts])
    return f


def encode_inputs(policy, inputs: Sequence[tuple[dict, str]], lang: Callable, batch_size: int = 16) -> dict:
    """(observation, instruction) pairs -> {representation: (N, F)} in input order."""
    parts: dict[str, list] = {}
    for i in range(0, len(inputs), batch_size):
        chunk = inputs[i:i + batch_size]
        batch = observation_batch(policy, stack_observations([o for o, _ in chunk]), lang([t for _, t in chunk]))
        for k, v in representations(policy, batch).items():
            parts.setdefault(k, []).append(v)
    return {k: np.concatenate(v, 0) for k, v in parts.items()}


# ----------------------------------------------------------------------------- queries
@dataclass
class Query:
    """One readout query: a rollout and the task it executed."""
    episode: object            # ectlab.eval.cells.Episode the rollout ran
    kind: str                  # "other_task_retrieval" or "task_failure"
    source_task: str
    executed_task: str
    instruction: str           # the delivered (perturbed) instruction

    @property
    def key(self) -> str:
        return self.episode.key


def matching_tasks(record: Mapping, trained_tasks: Sequence[str]) -> list[str]:
    """The trained tasks other than the source whose slot-mapped choice the rollout's executed
    choice matches, by the other-task branches of :func:`ectlab.eval.choice_labels.choice_label`."""
    from ..eval.cells import base_scene, same_scene_family
    from ..eval.choice_labels import executed_choice, goal_choice, mapped_choice
    from ..sim.scene import Scene
    from ..tasks.suites import get_task
    suite, task = str(record["suite"]), str(record["task"])
    spec = get_task(suite, task)
    goals = json.loads(record["goals"]) if isinstance(record["goals"], str) else record["goals"]
    scene = Scene.from_json(record["scene_json"])
    base = base_scene(spec, int(record["episode_seed"]), int(record["episode"]))
    requested = goal_choice(tuple(goals[0]))
    choice = executed_choice(record)
    out = []
    for t in trained_tasks:
        if t == task:
            continue
        other = get_task(suite, t)
        o = mapped_choice(tuple(other.goals[0]), base if same_scene_family(other, spec) else other, scene)
        if o.obj != choice.obj or choice.obj is None:
            continue
        if choice.obj == requested.obj:
            ok = choice.place is not None and choice.place != requested.place and choice.place == o.place
        else:
            ok = choice.place in (None, o.place)
        if ok:
            out.append(t)
    return out


def task_distances(record: Mapping, bank, trained_tasks: Sequence[str], metric: str = "euclid") -> dict[str, float]:
    """Distance of the rollout's trajectory to each trained task's nearest demonstration."""
    from ..eval.trajectories import record_trajectory
    d = bank.distances(record_trajectory(record), metric)
    out = {}
    for t in trained_tasks:
        m = bank.tasks == t
        out[t] = float(d[m].min()) if m.any() else float("inf")
    return out


def executed_task(record: Mapping, label: str, trained_tasks: Sequence[str], bank, choice_events: bool,
                  metric: str = "euclid") -> str:
    """The trained task a rollout executed (module docstring)."""
    dist = task_distances(record, bank, trained_tasks, metric)
    if label == QUERY_LABEL and choice_events:
        cands = matching_tasks(record, trained_tasks)
        if cands:
            return min(cands, key=lambda t: (dist[t], list(trained_tasks).index(t)))
    return min(trained_tasks, key=lambda t: (dist[t], list(trained_tasks).index(t)))


def select_queries(records, labels, episodes: Mapping[str, object], trained_tasks: Sequence[str], bank,
                   min_queries: int = 20, fallback_cell: str = "task") -> list[Query]:
    """The readout queries of one model on one suite (module docstring), in record order:
    other-task retrievals under a perturbed instruction, then (if fewer than ``min_queries``)
    the ``fallback_cell`` failures.

    ``records``: the model's rollout records (DataFrame), ``labels``: their behaviour labels
    (:func:`ectlab.eval.labels.label_records`), ``episodes``: {episode key: Episode} of the
    stored episodes the records came from; ``bank``: the suite's DemoBank."""
    from ..eval.labels import has_choice_events
    from ..tasks.suites import get_task
    events = has_choice_events(records)
    key_cols = ["suite", "task", "cell", "episode"]
    lab = {tuple(r[k] for k in key_cols): r for r in labels.to_dict("records")}
    rows = records.to_dict("records")
    trained = list(trained_tasks)

    def build(rec, kind):
        k = f"{rec['suite']}/{rec['task']}/{rec['cell']}/{rec['episode']}"
        if k not in episodes:
            raise KeyError(f"record {k} has no stored episode among the episode files given")
        row = lab.get(tuple(rec[c] for c in key_cols))
        label = row["coarse_label"] if row is not None else None
        exe = executed_task(rec, label, trained, bank, events)
        return Query(episodes[k], kind, str(rec["task"]), exe, str(rec["instruction"]))

    def perturbed(rec):
        return str(rec["instruction"]) != get_task(str(rec["suite"]), str(rec["task"])).instruction

    def label_of(rec):
        row = lab.get(tuple(rec[c] for c in key_cols))
        if row is None:
            raise KeyError(f"no behaviour label for record {tuple(rec[c] for c in key_cols)}")
        return row["coarse_label"]

    out = [build(r, QUERY_LABEL) for r in rows
           if label_of(r) == QUERY_LABEL and str(r["task"]) in trained and perturbed(r)]
    if len(out) < min_queries:
        have = {q.key for q in out}
        out += [build(r, "task_failure") for r in rows
                if r["cell"] == fallback_cell and not bool(r["success"]) and str(r["task"]) in trained
                and f"{r['suite']}/{r['task']}/{r['cell']}/{r['episode']}" not in have]
    return out


# ----------------------------------------------------------------------------- the readout
def mixed_scene_episode(query_ep, task: str, pool: Sequence, seed: int):
    """The mixed-scene control's episode for candidate ``task`` of a query: a seeded draw
    from the pool episodes whose scene differs from the query's."""
    others = [e for e in pool if e.scene_json != query_ep.scene_json]
    if not others:
        raise ValueError(f"mixed-scene control: no pool episode with a scene other than {query_ep.key}'s")
    rng = np.random.default_rng(derive_seed(seed, "mech-mixed-scene", query_ep.key, task))
    return others[int(rng.integers(len(others)))]


def readout_rows(policy, queries: Sequence[Query], candidates: Sequence[tuple[str, str]], lang: Callable,
                 pool: Sequence, obs: ObservationCache, seed: int, model_info: Mapping | None = None,
                 batch_size: int = 16) -> list[dict]:
    """One row per query x measure x representation: the executed task's rank among the
    candidates, its distance and the source task's (tfidf has one representation, ``text``).

    ``candidates``: (task, training instruction) per trained task, in order; ``pool``: the
    episodes the mixed-scene control draws observations from."""
    tasks = [t for t, _ in candidates]
    texts = [x for _, x in candidates]
    info = dict(model_info or {})
    rows: list[dict] = []
    if not queries:
        return rows
    exe = np.array([tasks.index(q.executed_task) for q in queries])
    src = np.array([tasks.index(q.source_task) for q in queries])
    n_layers = len(policy.prefix_layers) if policy_family(policy) == "prefix" else len(policy.backbone)
    names = variant_names(n_layers)
    dists: dict[str, dict[str, np.ndarray]] = {"scene_matched": {}, "mixed_scene": {}}
    per_query: dict[str, dict[str, list]] = {m: {n: [] for n in names} for m in dists}
    for q in queries:
        o = obs.get(q.episode)
        qrep = encode_inputs(policy, [(o, q.instruction)], lang, batch_size)
        matched = encode_inputs(policy, [(o, t) for t in texts], lang, batch_size)
        mixed = encode_inputs(policy, [(obs.get(mixed_scene_episode(q.episode, t, pool, seed)), x)
                                       for t, x in candidates], lang, batch_size)
        for m, reps in (("scene_matched", matched), ("mixed_scene", mixed)):
            for n in names:
                per_query[m][n].append(cosine_distances(qrep[n], reps[n])[0])
    for m in dists:
        for n in names:
            dists[m][n] = np.stack(per_query[m][n])
    dists["tfidf"] = {"text": tfidf_distances([q.instruction for q in queries], texts)}
    for m, by_rep in dists.items():
        for n, d in by_rep.items():
            ranks = executed_rank(d, exe)
            for i, q in enumerate(queries):
                rows.append({**info, "suite": q.episode.suite, "query": q.key, "cell": q.episode.cell,
                             "kind": q.kind, "source_task": q.source_task, "executed_task": q.executed_task,
                             "instruction": q.instruction, "measure": m, "representation": n,
                             "rank": int(ranks[i]), "n_candidates": len(tasks),
                             "d_executed": float(d[i, exe[i]]), "d_source": float(d[i, src[i]]),
                             "distances": [float(v) for v in d[i]]})
    return rows


def readout_table(rows, alpha: float = 0.05):
    """Per model x measure x representation: rank-1 / top-3 recovery with Wilson intervals,
    chance, mean rank, and how often the query is closer to the executed than to the source
    task (queries whose executed task is not the source); ``queries`` says how the query set
    was made (other-task retrievals, Task-cell failures added)."""
    import pandas as pd
    df = pd.DataFrame(rows)
    model_cols = [c for c in ("arch", "method", "scale", "seed") if c in df.columns]
    cols = model_cols + ["suite", "measure", "representation", "queries", "n", "n_candidates", "rank1_k", "rank1",
                         "rank1_lo", "rank1_hi", "rank1_chance", "top3_k", "top3", "top3_lo", "top3_hi",
                         "top3_chance", "mean_rank", "closer_to_executed", "n_executed_not_source"]
    if not len(df):
        return pd.DataFrame(columns=cols)
    order = {m: i for i, m in enumerate(MEASURES)}
    out = []
    for key, g in df.groupby(model_cols + ["suite", "measure", "representation"], sort=False):
        s = rank_summary(g["rank"].to_numpy(), int(g.n_candidates.iloc[0]), alpha)
        kinds = g.drop_duplicates("query").kind.value_counts()
        n_otr, n_fail = int(kinds.get(QUERY_LABEL, 0)), int(kinds.get("task_failure", 0))
        desc = f"{n_otr} other-task retrievals" + (f" + {n_fail} Task-cell failures added" if n_fail else "")
        diff = g[g.executed_task != g.source_task]
        out.append({**dict(zip(model_cols + ["suite", "measure", "representation"], key)), "queries": desc, **s,
                    "closer_to_executed": int((diff.d_executed < diff.d_source).sum()),
                    "n_executed_not_source": len(diff)})
    res = pd.DataFrame(out)
    res["_m"] = res.measure.map(order)
    res["_r"] = [VARIANTS.index(r) if r in VARIANTS else (len(VARIANTS) + int(r[5:]) if r.startswith("layer")
                                                          else -1) for r in res.representation]
    res = res.sort_values(model_cols + ["_m", "_r"], kind="stable").drop(columns=["_m", "_r"])
    res = res.reset_index(drop=True)
    for c in ("rank1", "rank1_lo", "rank1_hi", "top3", "top3_lo", "top3_hi", "mean_rank", "rank1_chance",
              "top3_chance"):
        res[c] = res[c].astype(float).round(4)
    return res[cols]


def readout_figure(rows, outputs: Sequence[str]) -> None:
    """The paper's Figure kv_executed_task per model: (a) histogram of the executed task's
    rank for scene-matched final-layer representation, TF-IDF and the mixed-scene control,
    chance dashed; (b) distance of the query to the executed vs the source task."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import pandas as pd

    from ..data.figures import save_figure
    df = pd.DataFrame(rows)
    models = [] if not len(df) else list(dict.fromkeys(df.arch))
    n = max(1, len(models))
    fig, axes = plt.subplots(n, 2, figsize=(9, 3.2 * n), squeeze=False)
    styles = {"scene_matched": ("scene-matched", "#1f77b4"), "tfidf": ("TF-IDF (text only)", "#ff7f0e"),
              "mixed_scene": ("mixed-scene control", "#7f7f7f")}
    if not models:
        for ax in axes[0]:
            ax.text(0.5, 0.5, "no queries", ha="center", va="center")
            ax.set_axis_off()
    for i, arch in enumerate(models):
        g = df[df.arch == arch]
        c = int(g.n_candidates.iloc[0])
        ax = axes[i, 0]
        width = 0.8 / 3
        for j, m in enumerate(("scene_matched", "tfidf", "mixed_scene")):
            rep = "text" if m == "tfidf" else "final"
            r = g[(g.measure == m) & (g.representation == rep)]["rank"].to_numpy()
            counts = np.bincount(r, minlength=c + 1)[1:c + 1]
            ax.bar(np.arange(1, c + 1) + (j - 1) * width, counts, width, label=styles[m][0], color=styles[m][1])
        nq = g["query"].nunique()
        ax.axhline(nq / c, ls="--", color="k", lw=0.8, label="chance")
        ax.set_xticks(range(1, c + 1))
        ax.set_xlabel("rank of the executed task")
        ax.set_ylabel("queries")
        ax.set_title(f"(a) {arch}: executed-task rank, {nq} queries", fontsize=9)
        ax.legend(fontsize=7)
        ax = axes[i, 1]
        s = g[(g.measure == "scene_matched") & (g.representation == "final")]
        ax.scatter(s.d_source, s.d_executed, s=12, color=styles["scene_matched"][1])
        hi = float(max(s.d_source.max(), s.d_executed.max(), 1e-6)) * 1.05
        ax.plot([0, hi], [0, hi], ls="--", color="k", lw=0.8)
        ax.set_xlim(0, hi)
        ax.set_ylim(0, hi)
        ax.set_xlabel("d(query, source task)")
        ax.set_ylabel("d(query, executed task)")
        ax.set_title(f"(b) {arch}: below the diagonal = closer to the executed task", fontsize=9)
    fig.tight_layout()
    for p in outputs:
        save_figure(fig, p)
    plt.close(fig)
