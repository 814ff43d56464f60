"""Mechanistic diagnostics (ectlab.mech) on a tiny untrained policy: readout ranks, TF-IDF,
single-call patching and persistent injection through the ordinary rollout runner."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from ectlab.eval.cells import make_episodes
from ectlab.eval.rollout import FlowPolicyAdapter, RolloutConfig, evaluate
from ectlab.mech import cache, injection, patching, readout
from ectlab.policy import NormStats, PolicyConfig, make_policy
from ectlab.seeding import derive_seed
from ectlab.tasks.suites import get_task, task_names

torch.set_num_threads(1)

TINY = dict(image_size=32, horizon=4, d_model=32, n_heads=2, n_prefix_layers=2, n_action_layers=2,
            vision_stem=2, vision_channels=(8, 16), vision_groups=4, grid=2, num_inference_steps=3)
TASKS = ["goal_01", "goal_02", "goal_03"]
SETTLE = 3
#: a rollout's discrete outcomes: what two rollouts of one episode whose policy calls were
#: batched differently must share exactly
OUTCOMES = ("success", "goal_status", "source_success", "steps", "first_success_step", "first_grasp_object",
            "final_places")
#: ... and how far their trajectories (metres) may differ: the float32 policy's last-bit
#: differences (batch-dependent summation order) feed back through the closed loop; over the
#: 8 steps of test_run_injection_and_its_table they reach ~1e-6 m (1e-9 after the first
#: chunk), so 0.1 mm leaves a margin of 100
TRAJ_ATOL = 1e-4


def tiny_policy(arch: str):
    torch.manual_seed(0)
    p = make_policy(PolicyConfig(arch=arch, **TINY)).eval()
    rng = np.random.default_rng(1)
    p.set_norm_stats(NormStats(tuple([-0.8] * 6 + [-1.0]), tuple([0.9] * 6 + [1.0]),
                               tuple(rng.normal(0, 0.1, 14).tolist()), tuple(rng.uniform(0.05, 0.3, 14).tolist())))
    return p


def embedding_table(texts) -> dict[str, np.ndarray]:
    """A fixed unit vector per text (the tests exercise plumbing, not language understanding)."""
    out = {}
    for t in texts:
        v = np.random.default_rng(derive_seed(0, "test-emb", t)).normal(size=384).astype(np.float32)
        out[t] = v / np.linalg.norm(v)
    return out


@pytest.fixture(scope="module")
def episodes():
    eps = {t: make_episodes("goal", t, "id", 2, 0, image_size=32) for t in TASKS}
    eps["task"] = make_episodes("goal", "goal_01", "task", 1, 0, image_size=32)
    return eps


@pytest.fixture(scope="module")
def table(episodes):
    texts = {get_task("goal", t).instruction for t in task_names("goal")}
    texts |= {e.instruction for es in episodes.values() for e in es}
    return embedding_table(texts)


@pytest.fixture(scope="module")
def obs_cache():
    c = readout.ObservationCache(SETTLE)
    yield c
    c.close()


@pytest.fixture(params=["prefix", "cross"])
def policy(request):
    return tiny_policy(request.param)


def candidates(tasks=TASKS):
    return [(t, get_task("goal", t).instruction) for t in tasks]


# ----------------------------------------------------------------------------- readout
def test_rank_function_on_a_hand_built_distance_matrix():
    d = np.array([[0.1, 0.5, 0.3, 0.9],      # target 0 nearest -> 1
                  [0.1, 0.5, 0.3, 0.9],      # target 1: 0.1 and 0.3 closer -> 3
                  [0.4, 0.4, 0.4, 0.2],      # target 0: only 0.2 strictly closer (ties count for it) -> 2
                  [0.2, 0.2, 0.2, 0.2]])     # all tied -> 1
    assert readout.executed_rank(d, [0, 1, 0, 3]).tolist() == [1, 3, 2, 1]
    assert readout.executed_rank(d, [3, 3, 3, 0]).tolist() == [4, 4, 1, 1]
    with pytest.raises(ValueError, match="target"):
        readout.executed_rank(d, [0, 1, 4, 0])
    with pytest.raises(ValueError, match=r"\(Q, C\)"):
        readout.executed_rank(d, [0, 1])
    s = readout.rank_summary([1, 3, 2, 1], 4)
    assert (s["rank1_k"], s["top3_k"], s["n"]) == (2, 4, 4)
    assert s["rank1"] == 0.5 and s["rank1_lo"] < 0.5 < s["rank1_hi"] and s["top3_hi"] == 1.0
    assert s["rank1_chance"] == 0.25 and s["top3_chance"] == 0.75


def test_tfidf_baseline_on_known_strings():
    cands = ["put the bowl on the plate", "put the mug on the plate", "open the drawer of the cabinet"]
    d = readout.tfidf_distances(["put the bowl on the plate", "open the cabinet drawer", "stack blocks"], cands)
    assert d.shape == (3, 3)
    assert d[0, 0] == pytest.approx(0.0, abs=1e-12)             # identical text
    assert d[0, 0] < d[0, 1] < d[0, 2]                          # shares 5 words with the mug task, 1 with the drawer
    assert readout.executed_rank(d, [2, 2, 0]).tolist()[:2] == [3, 1]   # the drawer query ranks the drawer task first
    assert np.allclose(d[2], 1.0)                               # no shared word: distance 1 to everything
    # shared words weigh by rarity: "bowl" (in one candidate) outweighs "the" (in all)
    e = readout.tfidf_distances(["the bowl"], cands)
    assert e[0, 0] < e[0, 1]


def test_encode_states_reproduce_the_policy_context(policy, episodes, table, obs_cache):
    ep = episodes["goal_01"][0]
    b = cache.observation_batch(policy, cache.stack_observations([obs_cache.get(ep)] * 2),
                                readout.lang_lookup(table)([ep.instruction, get_task("goal", "goal_02").instruction]))
    st = cache.encode_states(policy, b)
    ctx = policy.encode(b)
    if policy.cfg.arch == "prefix":
        assert all(torch.equal(k1, k2) and torch.equal(v1, v2) for (k1, v1), (k2, v2) in zip(st.context, ctx))
    else:
        assert torch.equal(st.context, ctx)
    reps = readout.representations(policy, b)
    assert set(reps) == set(readout.variant_names(2))
    assert all(r.shape[0] == 2 and r.dtype == np.float64 for r in reps.values())
    assert not np.array_equal(reps["final"][0], reps["final"][1])       # the instruction reaches the representation
    # the readout rebuilds exactly the observation the rollout's first call sees
    seen = {}

    class Spy(FlowPolicyAdapter):
        def act(self, obs, texts, keys=None):
            seen.setdefault(keys[0], {k: v[0].copy() for k, v in obs.items()})
            return super().act(obs, texts, keys=keys)
    evaluate(Spy(policy, embeddings=table), [ep], RolloutConfig(horizon=4, settle_steps=SETTLE, n_exec=4, n_envs=1))
    first = seen[(ep.key, 0)]
    assert all(np.array_equal(first[k], obs_cache.get(ep)[k]) for k in first)


def test_readout_ranks_the_matching_instruction_first(policy, episodes, table, obs_cache):
    """A query delivering candidate c's own instruction in the same scene has distance 0 to
    x_c under every representation (rank 1), and TF-IDF agrees."""
    qs = [readout.Query(episodes[t][0], "other_task_retrieval", t, t, get_task("goal", t).instruction) for t in TASKS]
    qs.append(readout.Query(episodes["goal_01"][1], "other_task_retrieval", "goal_01", "goal_03",
                            get_task("goal", "goal_03").instruction))
    pool = [e for t in TASKS for e in episodes[t]]
    rows = readout.readout_rows(policy, qs, candidates(), readout.lang_lookup(table), pool, obs_cache, seed=0,
                                model_info={"arch": policy.cfg.arch})
    sm = [r for r in rows if r["measure"] == "scene_matched"]
    assert {r["representation"] for r in sm} == set(readout.variant_names(2))
    assert all(r["rank"] == 1 and r["d_executed"] == pytest.approx(0.0, abs=1e-9) for r in sm)
    assert all(r["rank"] == 1 for r in rows if r["measure"] == "tfidf")
    mixed = [r for r in rows if r["measure"] == "mixed_scene" and r["representation"] == "final"]
    assert len(mixed) == 4 and all(r["d_executed"] > 1e-9 for r in mixed)   # other scenes: never identical
    last = [r for r in sm if r["query"] == qs[-1].key and r["representation"] == "final"][0]
    assert last["d_source"] > last["d_executed"]
    tab = readout.readout_table(rows)
    row = tab[(tab.measure == "scene_matched") & (tab.representation == "final")].iloc[0]
    assert (row.n, row.rank1_k, row.top3_k, row.n_candidates) == (4, 4, 4, 3)
    assert row.queries == "4 other-task retrievals" and row.closer_to_executed == 1 == row.n_executed_not_source
    assert readout.mixed_scene_episode(qs[0].episode, "goal_02", pool, 0).scene_json != qs[0].episode.scene_json
    with pytest.raises(ValueError, match="other than"):
        readout.mixed_scene_episode(qs[0].episode, "goal_02", [qs[0].episode], 0)


def test_executed_task_from_a_scripted_other_task_retrieval(episodes):
    """The expert carrying out goal_02 (mug on the plate) in a goal_01 Task-cell episode is an
    other-task retrieval whose executed task is goal_02; the same in an id episode (source
    wording delivered) is labelled alike but is no readout query."""
    from ectlab.eval.labels import label_records
    from ectlab.eval.trajectories import DemoBank, Trajectory
    from ectlab.eval.scripted import ScriptedPolicy, plan_for_episode
    ep, same_text = episodes["task"][0], episodes["goal_01"][0]
    plans = {e.key: plan_for_episode(e, goals=get_task("goal", "goal_02").goals, settle_steps=SETTLE)
             for e in (ep, same_text)}
    recs = evaluate(ScriptedPolicy(plans, n_exec=8, horizon=16), [ep, same_text],
                    RolloutConfig(horizon=max(map(len, plans.values())) + 20, settle_steps=SETTLE, n_exec=8,
                                  n_envs=2), model_info={"arch": "scripted"})
    rec = recs[0]
    import pandas as pd
    records = pd.DataFrame(recs)
    # a bank with one straight-line "demonstration" per task: the choice decides, not the bank
    line = lambda z: Trajectory(np.linspace([0, 0, z], [0.1, 0.1, z], 10), np.zeros(10))   # noqa: E731
    bank = DemoBank([(t, line(0.1 * i)) for i, t in enumerate(TASKS) for _ in range(2)])
    labels = label_records(records, bank, trained_tasks=TASKS)
    assert labels.coarse_label.tolist() == ["other_task_retrieval"] * 2
    assert readout.matching_tasks(rec, TASKS) == ["goal_02"] == readout.matching_tasks(recs[1], TASKS)
    eps = {ep.key: ep, same_text.key: same_text}
    qs = readout.select_queries(records, labels, eps, TASKS, bank, min_queries=1)
    assert [(q.key, q.kind, q.source_task, q.executed_task) for q in qs] == [
        (ep.key, "other_task_retrieval", "goal_01", "goal_02")]
    assert qs[0].instruction == ep.instruction != get_task("goal", "goal_01").instruction
    with pytest.raises(KeyError, match="no stored episode"):
        readout.select_queries(records, labels, {}, TASKS, bank, min_queries=1)
    # no other-task retrieval: the Task-cell failure is added, its executed task the nearest demo's
    collapsed = labels.assign(coarse_label="collapse")
    assert readout.select_queries(records, collapsed, eps, TASKS, bank, min_queries=0) == []
    fb = readout.select_queries(records, collapsed, eps, TASKS, bank, min_queries=1)
    dist = readout.task_distances(rec, bank, TASKS)
    assert [(q.key, q.kind, q.executed_task) for q in fb] == [(ep.key, "task_failure", min(dist, key=dist.get))]


# ----------------------------------------------------------------------------- patching
def test_patching_with_the_own_cache_reproduces_the_natural_decode(policy, episodes, table, obs_cache):
    lang = readout.lang_lookup(table)
    ep = episodes["goal_02"][0]
    o = cache.stack_observations([obs_cache.get(ep)])
    b = cache.observation_batch(policy, o, lang([ep.instruction]))
    noise = patching.query_noise(0, ep.key, policy.cfg.horizon, policy.cfg.action_dim)
    own = policy.encode(b)
    natural = patching.decode(policy, b, own, noise)
    again = policy.encode(cache.observation_batch(policy, o, lang([ep.instruction])))     # recomputed elsewhere
    for scope in cache.patch_scopes(policy):
        assert torch.equal(patching.decode(policy, b, cache.patch_layers(own, again, scope), noise), natural)
    other = policy.encode(cache.observation_batch(policy, o, lang([get_task("goal", "goal_03").instruction])))
    assert not torch.equal(patching.decode(policy, b, cache.patch_layers(own, other, "all"), noise), natural)
    if policy.cfg.arch == "prefix":
        fin = cache.patch_layers(own, other, "final")
        assert fin[0] is own[0] and fin[1] is other[1]
    else:
        with pytest.raises(ValueError, match="cross"):
            cache.patch_layers(own, other, "final")
    # the whole pipeline: the query delivers the source instruction (id cell), so the
    # source candidate's patch is the natural decode bit for bit and improves by exactly 0
    q = readout.Query(ep, "other_task_retrieval", "goal_02", "goal_03", ep.instruction)
    fake = lambda e, t: np.full((policy.cfg.horizon, 7), 0.1 * TASKS.index(t))   # noqa: E731
    rows = patching.patch_rows(policy, [q], candidates(), lang, obs_cache, seed=0, settle_steps=SETTLE,
                               model_info={"arch": policy.cfg.arch}, experts=fake)
    assert [r["scope"] for r in rows] == list(cache.patch_scopes(policy))
    for r in rows:
        nat, pat, _ = patching._arrays(r)
        assert np.array_equal(pat[TASKS.index("goal_02")], nat)
        assert np.array_equal(nat, natural[0].double().numpy())
        assert patching.l2_improvements(r, "goal_02") == (0.0, 0.0)


def test_patching_tables_on_known_decodes():
    h, a = 2, 7
    tasks = ["s", "e", "o"]
    expert = np.stack([np.full((h, a), v) for v in (1.0, -1.0, 0.0)])     # source +1, executed -1, other 0
    nat = np.full((h, a), 0.5)
    patched = np.stack([np.full((h, a), 0.75), np.full((h, a), 0.5), np.full((h, a), 0.5)])
    row = {"arch": "prefix", "suite": "goal", "scope": "final", "source_task": "s", "executed_task": "e",
           "tasks": tasks, "horizon": h, "action_dim": a, "natural": nat.ravel().tolist(),
           "patched": patched.ravel().tolist(), "expert": expert.ravel().tolist()}
    first, chunk = patching.l2_improvements(row, "s")
    assert first == pytest.approx(0.25 * np.sqrt(7)) and chunk == pytest.approx(0.25 * np.sqrt(14))
    assert patching.l2_improvements(row, "e") == (0.0, 0.0)
    sp = patching.specificity(row)
    # only the source patch moves (+0.25 everywhere): along the source chunk (+1: cos 1), against the
    # executed one (-1: cos -1), none along the zero chunk; toward each expert from 0.5: +1, -1, -1
    assert sp["cosine"] == pytest.approx(((1 + 0 + 0) / 3, (-1 + 0 + 0 + 0 + 0 + 0) / 6))
    assert sp["cosine_toward"] == pytest.approx(((1 + 0 + 0) / 3, (-1 - 1 + 0 + 0 + 0 + 0) / 6))
    assert sp["projection"] == pytest.approx(((0.25 * np.sqrt(14) + 0 + 0) / 3, -0.25 * np.sqrt(14) / 6))
    tab = patching.patching_table([row, dict(row)], B=200)
    src = tab[tab.target == "source"].iloc[0]
    assert src.first_l2_impr == pytest.approx(0.25 * np.sqrt(7), abs=1e-6) and src.first_pos_frac == 1.0
    assert src.first_lo == pytest.approx(src.first_hi, abs=1e-6)          # identical rows: a degenerate interval
    assert tab[tab.target == "executed"].iloc[0].chunk_pos_frac == 0.0
    spec = patching.specificity_table([row], B=200)
    cos = spec[spec.measure == "cosine_toward"].iloc[0]
    assert cos.specificity == pytest.approx(1 / 3 + 1 / 3, abs=1e-6)
    assert list(spec.measure) == list(patching.SPECIFICITY_MEASURES)
    m, lo, hi = patching.bootstrap_mean([0.0, 1.0, 2.0, 3.0], 500, 0)
    assert m == 1.5 and 0.0 <= lo < 1.5 < hi <= 3.0
    assert patching.bootstrap_mean([0.0, 1.0, 2.0, 3.0], 500, 0) == (m, lo, hi)        # seeded


# ----------------------------------------------------------------------------- injection
def test_pair_enumeration_only_pairs_target_objects_in_the_source_scene():
    goal = injection.enumerate_pairs("goal", task_names("goal"))
    assert len(goal) == 60                   # 9 object tasks, 72 ordered pairs, 12 share their object
    for suite, pairs in (("goal", goal), ("object", injection.enumerate_pairs("object", task_names("object")))):
        assert pairs
        for s, t in pairs:
            src, tgt = get_task(suite, s), get_task(suite, t)
            obj = injection.goal_object(tgt)
            assert obj in {o.name for o in src.objects} and obj != injection.goal_object(src) and s != t
    assert not any("goal_00" in p for p in goal)            # opening a drawer names no object
    obj = injection.enumerate_pairs("object", task_names("object"))
    assert ("object_00", "object_01") in obj                 # the can is in object_00's scene
    assert ("object_00", "object_04") not in obj             # the bowl is not
    everything = [(s, t) for s in task_names("object") for t in task_names("object") if s != t]
    assert set(obj) == {(s, t) for s, t in everything
                        if get_task("object", t).goals[0][1] in {o.name for o in get_task("object", s).objects}}


def _id_episodes(episodes):
    return {(t, e.episode): e for t in TASKS for e in episodes[t]}


def test_injecting_the_own_cache_equals_the_control_rollout(policy, episodes, table, obs_cache):
    """Injecting, at its single call, the cache computed from the rollout's own first
    observation reproduces the control step for step; with several calls, a row injected in
    a lockstep batch leaves the other rows' rollouts exactly as in the control."""
    ep = episodes["goal_01"][0]
    lang = readout.lang_lookup(table)
    own = policy.encode(cache.observation_batch(policy, cache.stack_observations([obs_cache.get(ep)]),
                                                lang([ep.instruction])))
    one_call = RolloutConfig(horizon=4, settle_steps=SETTLE, n_exec=4, n_envs=1)
    control = evaluate(FlowPolicyAdapter(policy, embeddings=table, seed=3), [ep], one_call)
    ad = injection.InjectionAdapter(policy, {ep.key: own}, embeddings=table, seed=3)
    injected = evaluate(ad, [ep], one_call)
    assert injected == control and ad.injected_calls == {ep.key: 1}
    several = RolloutConfig(horizon=12, settle_steps=SETTLE, n_exec=2, n_envs=2)
    pair = [episodes["goal_02"][0], episodes["goal_03"][0]]
    base = evaluate(FlowPolicyAdapter(policy, embeddings=table, seed=3), pair, several)
    other = policy.encode(cache.observation_batch(policy, cache.stack_observations([obs_cache.get(ep)]),
                                                  lang([ep.instruction])))
    ad = injection.InjectionAdapter(policy, {pair[1].key: other}, embeddings=table, seed=3)
    mixed = evaluate(ad, pair, several)
    # the untouched row, bit for bit: a fair claim here, since both runs decode the same
    # two-row batch at every call (the injected row, too, runs all 6 calls)
    assert mixed[0] == base[0]
    assert mixed[1]["traj"] != base[1]["traj"]                   # the injected row moves differently
    assert ad.injected_calls == {pair[1].key: base[1]["n_policy_calls"]} == {pair[1].key: 6}


def test_injection_replaces_the_cache_at_every_call(policy, episodes, table):
    """Under injection the decode no longer reads the live observation: every chunk is the
    decode of the injected cache with that call's noise (computed here independently)."""
    chunks = []

    class Rec(injection.InjectionAdapter):
        def act(self, obs, texts, keys=None):
            out = super().act(obs, texts, keys=keys)
            chunks.append((keys[0][1], out[0].copy()))
            return out
    ep = episodes["goal_02"][1]
    tgt = episodes["goal_03"][1]
    obs = readout.ObservationCache(SETTLE)
    lang = readout.lang_lookup(table)
    ctx = policy.encode(cache.observation_batch(policy, cache.stack_observations([obs.get(tgt)]),
                                                lang([tgt.instruction])))
    obs.close()
    ad = Rec(policy, {ep.key: ctx}, noise_keys={ep.key: "control-key"}, embeddings=table, seed=5)
    rec = evaluate(ad, [ep], RolloutConfig(horizon=9, settle_steps=SETTLE, n_exec=3, n_envs=1))[0]
    assert len(chunks) == rec["n_policy_calls"] == 3
    dummy = {"lang_emb": torch.zeros(1, 384)}
    for c, got in chunks:
        g = torch.Generator().manual_seed(derive_seed(5, "control-key", c))
        noise = torch.randn(1, policy.cfg.horizon, policy.cfg.action_dim, generator=g)
        want = policy.sample_actions(dummy, noise=noise, context=ctx)[0].numpy()
        assert np.array_equal(got, want.astype(got.dtype))
    with pytest.raises(ValueError, match="keys"):
        ad.act({}, [])


def test_run_injection_and_its_table(episodes, table):
    policy = tiny_policy("prefix")
    pairs = [("goal_01", "goal_02"), ("goal_02", "goal_03"), ("goal_03", "goal_01")]
    assert set(pairs) <= set(injection.enumerate_pairs("goal", TASKS))
    cfg = RolloutConfig(horizon=8, settle_steps=SETTLE, n_exec=4, n_envs=4)
    recs = injection.run_injection(policy, pairs, _id_episodes(episodes), 2, cfg, table, seed=0,
                                   model_info={"arch": "prefix", "method": "standard", "scale": 100, "seed": 0})
    assert len(recs) == 3 * 2 + 3 * 2
    ctrl = [r for r in recs if r["condition"] == "control"]
    inj = [r for r in recs if r["condition"] == "injected"]
    assert all(r["injected_calls"] == 0 for r in ctrl) and all(r["injected_calls"] == r["n_policy_calls"] for r in inj)
    assert {r["cell"] for r in inj} == {"inject:goal_02", "inject:goal_03", "inject:goal_01"}
    # the controls are the ordinary rollouts of the id episodes (same noise, same runner):
    # the same outcomes, and the same trajectories to float precision -- not bit for bit,
    # since the controls' policy calls share a batch with injected rollouts, and a batched
    # matmul's summation order (so the last bits of an action) depends on the batch
    plain = evaluate(FlowPolicyAdapter(policy, embeddings=table, seed=0), [r for t in TASKS for r in episodes[t]], cfg,
                     model_info={"arch": "prefix", "method": "standard", "scale": 100, "seed": 0})
    by_key = {(r["task"], r["episode"]): r for r in plain}
    for r in ctrl:
        p = by_key[(r["task"], r["episode"])]
        assert {k: r[k] for k in OUTCOMES} == {k: p[k] for k in OUTCOMES}
        assert np.allclose(r["traj"], p["traj"], rtol=0, atol=TRAJ_ATOL)
    out = injection.pair_outcomes(recs, pairs, "goal")
    assert len(out) == 3 * 2 * 2
    assert np.allclose(out.target_shift, out.d_source - out.d_target)
    assert (out.closer == (out.d_target < out.d_source)).all()
    tab = injection.injection_table(out)
    row = tab.iloc[0]
    assert (row.pairs, row.rollouts_per_condition, row.rollouts) == (3, 2, 6)
    assert row.injected_closer == int(out[out.condition == "injected"].closer.sum())
    assert row.pairs_all_closer + row.pairs_none_closer <= 3


def test_injection_table_on_known_outcomes():
    import pandas as pd
    rows = []
    for (s, t), inj_closer in ((("a", "b"), [True, True]), (("a", "c"), [False, False]), (("b", "c"), [True, False])):
        for r, c in enumerate(inj_closer):
            rows.append(dict(suite="goal", source_task=s, target_task=t, rollout=r, condition="injected",
                             d_target=0.1 if c else 0.3, d_source=0.2, closer=c, target_shift=0.2 - (0.1 if c else 0.3),
                             source_completed=False, target_completed=(s, t) == ("a", "b") and r == 0))
            rows.append(dict(suite="goal", source_task=s, target_task=t, rollout=r, condition="control",
                             d_target=0.25, d_source=0.05, closer=False, target_shift=-0.2, source_completed=True,
                             target_completed=None))
    tab = injection.injection_table(pd.DataFrame(rows)).iloc[0]
    assert (tab.pairs, tab.rollouts, tab.injected_closer, tab.control_closer) == (3, 6, 3, 0)
    assert (tab.pairs_all_closer, tab.pairs_none_closer, tab.pairs_larger_shift) == (1, 1, 3)
    assert (tab.control_completes_source, tab.injected_completes_target, tab.injected_completes_source) == (6, 1, 0)
