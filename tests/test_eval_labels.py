"""Automatic behaviour labels: NN task, coarse label rule, horizons from demos, stress probe."""
import json

import numpy as np
import pytest

from ectlab.data.demos import generate_demos
from ectlab.eval import choice_labels as CL
from ectlab.eval import labels as L
from ectlab.eval import stress as ST
from ectlab.eval import trajectories as TJ
from ectlab.eval.cells import base_scene, invalid_reason
from ectlab.eval.rollout import suite_horizons
from ectlab.data.expert import run_expert
from ectlab.sim.env import ManipulationEnv
from ectlab.tasks.suites import get_task

TASKS = ("goal_01", "goal_03")


@pytest.fixture(scope="module")
def demo_files(tmp_path_factory):
    d = tmp_path_factory.mktemp("eval_demos")
    paths = []
    for t in TASKS:
        p = d / f"{t}.hdf5"
        generate_demos(out_path=str(p), suite="goal", task=t, n_demos=2, max_attempts=6, seed=0, layout_noise=0.02,
                       waypoint_noise=0.005, image_size=32, control_hz=20, physics_dt=0.002)
        paths.append(p)
    return paths


def _expert_record(task, source_task, seed, success=False, every=5):
    """A rollout-like record of the expert doing ``task``, labelled as an episode of ``source_task``."""
    spec = get_task("goal", task)
    scene = base_scene(spec, 100 + seed, 0)
    env = ManipulationEnv(scene, 32, render=False)
    env.reset()
    traj, objs, t = [], {o.name: [] for o in scene.objects}, [0]

    def on_step(obs, a):
        if t[0] % every == 0:
            p = env.tcp_pos()
            traj.append([*map(float, p), env.gripper_opening()])
            for k in objs:
                objs[k].append([*map(float, env.body_pos(k))])
        t[0] += 1
    run_expert(env, spec.goals, np.random.default_rng(seed), 0.005, on_step=on_step)
    return {"suite": "goal", "task": source_task, "cell": "task", "episode": seed, "success": success,
            "source_success": False, "traj": traj, "objects_traj": json.dumps(objs)}


def test_suite_horizons_from_demo_files(demo_files):
    import h5py
    longest = 0
    for p in demo_files:
        with h5py.File(p) as f:
            longest = max(longest, max(int(g.attrs["num_samples"]) for g in f["data"].values()))
    h = suite_horizons({"goal": demo_files}, margin_frac=0.2, margin_min=30)
    assert h == {"goal": longest + max(30, int(np.ceil(0.2 * longest)))}


def test_nearest_demo_and_coarse_labels(demo_files):
    bank = TJ.DemoBank.from_files(demo_files, suite="goal")
    assert sorted(set(bank.tasks)) == list(TASKS)
    for m in TJ.METRICS:
        assert bank.threshold(m) > 0
    # the expert doing goal_03 under a goal_01 instruction: other-task retrieval, by both metrics
    rec = _expert_record("goal_03", "goal_01", seed=1)
    lab = L.label_records([rec], {"goal": bank}).iloc[0]
    assert lab["nn_task_euclid"] == "goal_03" and lab["nn_task_dtw"] == "goal_03"
    assert lab["coarse_label"] == "other_task_retrieval" and not lab["nn_is_source"]
    # ... doing its own source task but failing: source retrieval; succeeding: correct
    rec2 = _expert_record("goal_01", "goal_01", seed=2)
    assert L.label_records([rec2], bank).iloc[0]["coarse_label"] == "source_retrieval"
    rec2["success"] = True
    assert L.label_records([rec2], bank).iloc[0]["coarse_label"] == "correct"
    # a trajectory far from every demonstration: collapse
    far = dict(rec2, success=False, traj=[[0.3, -0.3, 0.05 + 0.001 * k, 0.11] for k in range(40)],
               objects_traj=json.dumps({"cube": [[0.3, -0.3, 0.0]] * 40}))
    assert L.label_records([far], bank).iloc[0]["coarse_label"] == "collapse"


def test_coarse_label_rule_order():
    assert L.coarse_label(True, "b", 9.0, "a", 1.0) == "correct"
    assert L.coarse_label(False, "a", 2.0, "a", 1.0) == "collapse"
    assert L.coarse_label(False, "a", 0.5, "a", 1.0) == "source_retrieval"
    assert L.coarse_label(False, "b", 0.5, "a", 1.0) == "other_task_retrieval"


def test_dtw_matches_reference():
    rng = np.random.default_rng(0)
    a, bank = rng.normal(size=(7, 3)), rng.normal(size=(3, 9, 3))

    def ref(x, y):
        n, m = len(x), len(y)
        acc = np.full((n + 1, m + 1), np.inf)
        acc[0, 0] = 0
        for i in range(1, n + 1):
            for j in range(1, m + 1):
                acc[i, j] = np.linalg.norm(x[i - 1] - y[j - 1]) + min(acc[i - 1, j], acc[i, j - 1], acc[i - 1, j - 1])
        return acc[n, m] / (n + m)
    np.testing.assert_allclose(TJ.dtw_distances(a, bank), [ref(a, b) for b in bank])


def test_swap_and_shift_stress_episodes():
    eps = ST.make_stress_episodes("object_00", 2, seed=0)
    spec = get_task("object", "object_00")
    for e in eps:
        base = base_scene(spec, 0, e.episode)
        named, slot_obj = e.info["named"], e.info["slot_object"]
        assert named == "cube" and slot_obj != named and e.instruction == spec.instruction
        scene = e.scene
        assert scene.object(named).pos == base.object(slot_obj).pos          # named object moved away
        d = np.subtract(scene.object(slot_obj).pos, base.object(named).pos)  # other object in the slot, shifted
        assert np.hypot(*d) == pytest.approx(ST.STRESS_SHIFT)
        assert invalid_reason(scene, e.goals) is None
    e = eps[0]
    recs = [{"suite": "object", "task": "object_00", "episode": 0, "first_close_object": e.info["slot_object"],
             "first_close_dist": 0.01, "success": False}]
    out = ST.stress_outcomes(recs, eps)
    assert out.iloc[0]["choice"] == "slot_object"
    assert ST.stress_choice({"first_close_object": "cube"}, e) == "named_object"
    assert ST.stress_choice({"first_close_object": None}, e) == "no_grasp"
    assert ST.stress_choice({"first_grasp_step": 40, "first_grasp_object": "cube", "first_close_object": "can"}, e) == "named_object"


# ----------------------------------------------------------------------------- choice labels
@pytest.fixture(scope="module")
def scripted_records():
    """Scripted rollouts through the real evaluation loop (settle steps included): on two Goal
    Swap episodes of goal_01 ("put the bowl on the plate"), the expert doing the requested task
    in the episode's scene, the source task planned in the base (training) layout, another
    trained task whose object was not swapped, and nothing at all."""
    from ectlab.eval.cells import make_episodes
    from ectlab.eval.rollout import RolloutConfig, evaluate
    from ectlab.eval.scripted import ScriptedPolicy, plan_for_episode
    eps = make_episodes("goal", "goal_01", "swap", 2, 0, image_size=32)
    other = {}
    for e in eps:
        swapped = set(e.info["swapped"])
        other[e.key] = next(t for t in ("goal_03", "goal_04", "goal_02")
                            if get_task("goal", t).goals[0][1] not in swapped)
    plans = {
        "requested": {e.key: plan_for_episode(e) for e in eps},
        "source": {e.key: plan_for_episode(e, e.source_goals, scene="base") for e in eps},
        "other": {e.key: plan_for_episode(e, get_task("goal", other[e.key]).goals, scene="base") for e in eps},
        "zero": {},
    }
    cfg = RolloutConfig(n_exec=8, n_envs=2, horizon=260, settle_steps=10)
    return {k: evaluate(ScriptedPolicy(p, n_exec=8), eps, cfg) for k, p in plans.items()}, other


TRAINED = ["goal_00", "goal_01", "goal_02", "goal_03", "goal_04"]


def test_choice_events_recorded(scripted_records):
    recs, _ = scripted_records
    for r in recs["requested"]:
        assert r["success"] and r["first_grasp_object"] == "bowl"
        assert json.loads(r["final_places"])["bowl"] == "on:plate"
    for r in recs["source"]:
        assert not r["success"] and r["first_grasp_object"] != "bowl"
        assert json.loads(r["final_places"])[r["first_grasp_object"]] == "on:plate"
    for r in recs["zero"]:
        assert r["first_grasp_step"] is None and r["first_pull_step"] is None


@pytest.mark.parametrize("kind, expected", [("requested", "correct"), ("source", "source_retrieval"),
                                            ("other", "other_task_retrieval"), ("zero", "collapse")])
def test_choice_labels_on_scripted_rollouts(scripted_records, kind, expected):
    recs, _ = scripted_records
    for r in recs[kind]:
        c = CL.record_choices(r, TRAINED)
        assert c["choice_label"] == expected, (kind, c)
        assert c["threeway"] == CL.THREEWAY[expected]


def test_source_choice_is_the_slot_object(scripted_records):
    recs, _ = scripted_records
    for r in recs["source"]:
        c = CL.record_choices(r, TRAINED)
        assert c["requested_choice"] == "bowl@on:plate"
        assert c["source_choice"] == f"{r['first_grasp_object']}@on:plate" == c["choice"]


def test_choice_label_rule():
    req, src = CL.Choice("bowl", "in:basket"), CL.Choice("bowl", "on:plate")
    others = [CL.Choice("mug", "on:plate")]
    assert CL.choice_label(True, CL.Choice(None), req, src, others) == "correct"
    assert CL.choice_label(False, CL.Choice(None), req, src, others) == "collapse"
    # the requested object put where the source task puts it: source retrieval (Task cell R_g3)
    assert CL.choice_label(False, CL.Choice("bowl", "on:plate"), req, src, others) == "source_retrieval"
    assert CL.choice_label(False, CL.Choice("bowl", None), req, src, others) == "near_correct"
    assert CL.choice_label(False, CL.Choice("bowl", "at:table_center"), req, src, others) == "near_correct"
    assert CL.choice_label(False, CL.Choice("mug", None), req, src, others) == "other_task_retrieval"
    assert CL.choice_label(False, CL.Choice("mug", "in:basket"), req, src, others) == "collapse"
    assert CL.choice_label(False, CL.Choice("can", "on:plate"), req, src, others) == "collapse"


def test_trajectory_label_drops_settle_steps(scripted_records, demo_files):
    """A source replay that starts with the settle steps still lies nearest the source task's
    demonstrations, and nearer once the settle samples are dropped."""
    recs, _ = scripted_records
    bank = TJ.DemoBank.from_files(demo_files, suite="goal")
    for r in recs["source"]:
        for m in TJ.METRICS:
            kept = bank.distances(TJ.record_trajectory(r, drop_settle=False), m)
            dropped = bank.distances(TJ.record_trajectory(r), m)
            assert bank.tasks[int(np.argmin(dropped))] == "goal_01"
            assert dropped.min() < kept.min()
    df = L.label_records(recs["source"] + recs["requested"], bank, trained_tasks=TRAINED)
    assert (df.label_source == "choice").all()
    assert list(df.coarse_label) == ["source_retrieval"] * 2 + ["correct"] * 2
    assert set(df.traj_label_euclid) <= set(L.TRAJ_LABELS) and df.tau_euclid.gt(0).all()


def test_tau_calibrated_on_successful_id_rollouts(demo_files):
    bank = TJ.DemoBank.from_files(demo_files, suite="goal")
    recs = [dict(_expert_record("goal_01", "goal_01", seed=s, success=True), cell="id") for s in range(5)]
    df = L.label_records(recs, bank)
    d = df.nn_dist_euclid.to_numpy()
    assert (df.tau_source_euclid == "id_success").all()
    np.testing.assert_allclose(df.tau_euclid, np.percentile(d, TJ.THRESHOLD_PERCENTILE))
    df4 = L.label_records(recs[:4], bank)
    assert (df4.tau_source_euclid == "demos").all()
    np.testing.assert_allclose(df4.tau_euclid, bank.threshold("euclid"))
