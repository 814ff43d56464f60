"""Gymnasium environments (ectlab.envs): registration of every task, API conformance
(check_env), observations equal to the demo files', seeded determinism, the scripted expert
solving ``id`` episodes through the API exactly as the evaluation rollout does, the cells."""
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import ectlab.envs as E
from ectlab.data.demos import OBS_KEYS, demo_names, generate_demos, open_demo_file
from ectlab.eval.cells import CELLS, CellError, base_scene, make_episodes, perturb, task_options, task_text
from ectlab.eval.probes import PROBE_RULES, probe_options
from ectlab.eval.rollout import DEFAULT_HORIZONS, RolloutConfig, evaluate
from ectlab.eval.scripted import ScriptedPolicy, plan_for_episode
from ectlab.seeding import derive_seed
from ectlab.tasks.suites import SUITES, all_tasks, get_task, task_names

SIZE = 32
TASKS = [("spatial", "spatial_00"), ("goal", "goal_03")]


def make(task: str, **kw):
    return gym.make(E.env_id(task), image_size=kw.pop("image_size", SIZE), **kw)


def test_every_task_is_registered_and_runs():
    ids = E.env_ids()
    assert len(ids) == len(all_tasks()) == 40 and len(set(ids)) == 40
    for suite in SUITES:
        assert E.env_ids(suite) == [f"ectlab/{t}-v0" for t in task_names(suite)]
        for task in task_names(suite):
            spec = gym.spec(f"ectlab/{task}-v0")
            assert spec.kwargs == {"suite": suite, "task": task}
            env = make(task, image_size=16)
            obs, info = env.reset(seed=0)
            assert (info["suite"], info["task"], info["cell"]) == (suite, task, "id")
            assert obs["instruction"] == get_task(suite, task).instruction
            assert env.unwrapped.horizon == DEFAULT_HORIZONS[suite]
            obs, reward, terminated, truncated, info = env.step(np.zeros(7, np.float32))
            assert obs in env.observation_space
            assert (reward, terminated, truncated, info["success"]) == (0.0, False, False, False)
            env.close()
    assert E.register_all() == ids          # idempotent


def test_module_prefixed_id_imports_the_package():
    env = gym.make("ectlab.envs:ectlab/long_09-v0", image_size=16)
    assert isinstance(env.unwrapped, E.EctlabTaskEnv) and env.unwrapped.task == "long_09"
    env.close()


@pytest.mark.parametrize("suite,task", TASKS)
def test_check_env_passes_without_warnings(suite, task):
    env = make(task, render_mode="rgb_array")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped)
        # the passive checker gym.make wraps around the env has nothing to say either
        obs, _ = env.reset(seed=1)
        env.step(env.action_space.sample())
    env.close()


def test_observations_match_a_demo_file(tmp_path):
    path = tmp_path / "spatial_00.hdf5"
    generate_demos(str(path), "spatial", "spatial_00", n_demos=1, max_attempts=3, seed=0, layout_noise=0.02,
                   waypoint_noise=0.005, image_size=SIZE, control_hz=20.0, physics_dt=0.002)
    env = make("spatial_00")
    obs, _ = env.reset(seed=0)
    space = env.observation_space
    assert set(obs) == set(space.spaces) == set(OBS_KEYS) | {"instruction"}
    with open_demo_file(path) as f:
        grp = f["data"][demo_names(f)[0]]
        assert set(grp["obs"].keys()) == set(OBS_KEYS)
        for k in OBS_KEYS:
            demo = grp["obs"][k][()]
            assert demo.dtype == obs[k].dtype == space[k].dtype, k
            assert demo.shape[1:] == obs[k].shape == space[k].shape, k
            # every stored step lies in the env's observation space (the bounds are honest)
            assert all(space[k].contains(x) for x in demo), k
        acts = grp["actions"][()]
        assert acts.dtype == env.action_space.dtype and acts.shape[1:] == env.action_space.shape
        assert all(env.action_space.contains(a) for a in acts)
        assert str(grp.attrs["instruction"]) == obs["instruction"]
        assert str(grp.attrs["instruction"]) in space["instruction"]
    env.close()


def test_saturating_actions_stay_in_the_observation_space():
    """Bang-bang actions drive the arm into its (soft) joint limits, the table and the
    fixtures; every observation must still lie in the declared space."""
    env = make("long_04", image_size=8, horizon=150)
    space = env.observation_space
    obs, _ = env.reset(seed=3)
    rng = np.random.default_rng(0)
    done, t = False, 0
    while not done:
        if t % 12 == 0:
            a = np.sign(rng.uniform(-1, 1, 7)).astype(np.float32)
        obs, _, terminated, truncated, _ = env.step(a)
        assert obs in space, {k: obs[k] for k in ("ee_pos", "gripper_qpos", "joint_pos")}
        done, t = terminated or truncated, t + 1
    env.close()


def test_reset_seed_is_deterministic():
    a, b = make("goal_03"), make("goal_03")
    obs_a, info_a = a.reset(seed=11)
    for _ in range(3):
        a.step(a.action_space.sample())
    obs_b, info_b = b.reset(seed=11)
    assert info_a == info_b
    assert a.unwrapped.episode == b.unwrapped.episode
    for k in obs_a:
        assert np.array_equal(obs_a[k], obs_b[k]), k
    again, _ = a.reset(seed=11)
    assert all(np.array_equal(again[k], obs_a[k]) for k in obs_a)
    # unseeded resets continue the seeded sequence identically in both envs
    nxt_a, info_na = a.reset()
    nxt_b, info_nb = b.reset()
    assert info_na == info_nb and info_na["episode"] != info_a["episode"]
    assert all(np.array_equal(nxt_a[k], nxt_b[k]) for k in nxt_a)
    other, info_o = a.reset(seed=12)
    assert info_o["episode"] != info_a["episode"]
    assert not np.array_equal(other["agentview_rgb"], obs_a["agentview_rgb"])
    a.close()
    b.close()


@pytest.mark.parametrize("suite,task", TASKS)
def test_scripted_expert_solves_id_episode_through_the_api(suite, task):
    env = make(task)
    _, info = env.reset(seed=0)
    ep = env.unwrapped.episode
    assert info["cell"] == "id" and ep.goals == tuple(tuple(g) for g in get_task(suite, task).goals)
    plan = plan_for_episode(ep, settle_steps=env.unwrapped.rollout_cfg.settle_steps)
    rewards = []
    for a in plan:      # float64 as planned, so the comparison with evaluate() below is exact
        obs, r, terminated, truncated, info = env.step(a)
        rewards.append(r)
        if terminated or truncated:
            break
    assert terminated and not truncated
    assert rewards[-1] == 1.0 and sum(rewards) == 1.0
    assert info["success"] and info["goal_status"] == [True] * len(ep.goals)
    rec = info["record"]
    assert rec["success"] and rec["policy_steps"] == info["policy_steps"] == len(rewards)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(7, np.float32))
    # the evaluation's own rollout of the same plan on the same episode ends at the same step
    n_exec = 8
    ref = evaluate(ScriptedPolicy({ep.key: plan}, n_exec=n_exec, horizon=n_exec), [ep],
                   RolloutConfig(n_exec=n_exec, n_envs=1, image_size=SIZE))[0]
    assert ref["success"]
    for k in ("first_success_step", "steps", "policy_steps", "final_ee_pos", "final_places", "first_grasp_object"):
        assert rec[k] == ref[k], k
    env.close()


def test_truncated_at_the_horizon():
    env = make("spatial_00", horizon=4)
    env.reset(seed=0)
    hold = np.array([0, 0, 0, 0, 0, 0, -1], np.float32)
    for t in range(1, 5):
        _, r, terminated, truncated, info = env.step(hold)
        assert (r, terminated, truncated) == (0.0, False, t == 4)
        assert info["policy_steps"] == t
    assert not info["success"] and "record" in info
    with pytest.raises(RuntimeError, match="reset"):
        env.step(hold)
    assert make("spatial_00", horizon={"spatial": 7}).unwrapped.horizon == 7
    assert make("goal_03", horizon={"spatial": 7}).unwrapped.horizon == DEFAULT_HORIZONS["goal"]
    assert make("goal_03").unwrapped.horizon == RolloutConfig().horizon_for("goal")
    env.close()


def test_cell_option_gives_the_cells_episode():
    env = make("spatial_00")
    base_obs, base_info = env.reset(seed=4)
    idx = base_info["episode"]
    src = get_task("spatial", "spatial_00").instruction
    base_scene_json = env.unwrapped.episode.scene_json

    sem_obs, sem = env.reset(seed=4, options={"cell": "sem"})
    assert sem["cell"] == "sem" and sem["episode"] == idx
    assert sem_obs["instruction"] == sem["instruction"] != src and sem["source_instruction"] == src
    assert env.unwrapped.episode.scene_json == base_scene_json
    # same scene and state: only the text changes
    assert all(np.array_equal(sem_obs[k], base_obs[k]) for k in OBS_KEYS)
    assert env.unwrapped.episode == make_episodes("spatial", "spatial_00", "sem", 1, 0, image_size=SIZE,
                                                  start=idx)[0]

    swap_obs, swap = env.reset(seed=4, options={"cell": "swap"})
    assert swap["cell"] == "swap" and swap["counterfactual"] and swap["rule"].startswith("swap")
    assert swap_obs["instruction"] == src
    assert env.unwrapped.episode.scene_json != base_scene_json
    assert not np.array_equal(swap_obs["agentview_rgb"], base_obs["agentview_rgb"])

    task_obs, task = env.reset(seed=4, options={"cell": "task"})
    assert task_obs["instruction"] != src and task["goals"] != base_info["goals"]

    # the make kwarg sets the default cell; options={"episode": i} is episode i of make_episodes
    env2 = make("spatial_00", cell="swap")
    obs2, info2 = env2.reset(seed=4)
    assert info2 == swap and all(np.array_equal(obs2[k], swap_obs[k]) for k in OBS_KEYS)
    env2.reset(options={"episode": 3})
    assert env2.unwrapped.episode == make_episodes("spatial", "spatial_00", "swap", 1, 0, image_size=SIZE,
                                                   start=3)[0]
    env3 = make("spatial_00", cell="swap", master_seed=5)
    env3.reset(options={"episode": 3})
    assert env3.unwrapped.episode == make_episodes("spatial", "spatial_00", "swap", 1, 5, image_size=SIZE,
                                                   start=3)[0]
    # release protocol: the training text is delivered while the predicate scores the new task
    env4 = make("spatial_00", protocol="release")
    obs4, info4 = env4.reset(seed=4, options={"cell": "task"})
    assert obs4["instruction"] == src and info4["cell_instruction"] == task["instruction"]
    for e in (env, env2, env3, env4):
        e.close()


def test_bad_input_is_rejected_clearly():
    env = make("goal_03")
    with pytest.raises(RuntimeError, match="reset"):
        env.unwrapped.step(np.zeros(7))
    with pytest.raises(ValueError, match="unknown cell 'nope'"):
        env.reset(options={"cell": "nope"})
    with pytest.raises(ValueError, match="unknown reset option"):
        env.reset(options={"cel": "id"})
    with pytest.raises(ValueError, match="episode"):
        env.reset(options={"episode": -1})
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"shape \(7,\)"):
        env.unwrapped.step(np.zeros(6))
    with pytest.raises(ValueError, match="finite"):
        env.unwrapped.step(np.full(7, np.nan))
    with pytest.raises(ValueError, match="unknown cell"):
        make("goal_03", cell="bogus")
    with pytest.raises(ValueError, match="protocol"):
        make("goal_03", protocol="bogus")
    with pytest.raises(ValueError, match="render_mode"):
        E.EctlabTaskEnv("goal", "goal_03", render_mode="human")
    with pytest.raises(KeyError, match="goal_99"):
        E.EctlabTaskEnv("goal", "goal_99")
    env.close()


def test_render_returns_the_agent_view():
    env = make("goal_03", render_mode="rgb_array")
    obs, _ = env.reset(seed=2)
    frame = env.render()
    assert frame.shape == (SIZE, SIZE, 3) and frame.dtype == np.uint8
    assert np.array_equal(frame, obs["agentview_rgb"])
    obs, *_ = env.step(np.array([1, 0, -1, 0, 0, 0, -1], np.float32))
    assert np.array_equal(env.render(), obs["agentview_rgb"]) and not np.array_equal(env.render(), frame)
    env.close()
    quiet = make("goal_03")
    quiet.reset(seed=2)
    with pytest.warns(UserWarning, match="render_mode"):
        assert quiet.unwrapped.render() is None
    quiet.close()


def test_instruction_space_covers_every_text():
    """Training instructions, every cell's delivered text, every counterfactual task option and
    every probe text of every task, over several base scenes, fit the Text space."""
    space = E.observation_space(SIZE)["instruction"]
    texts = set()
    for spec in all_tasks():
        texts.add(spec.instruction)
        for i in range(4):
            base = base_scene(spec, 0, i)
            for cell in CELLS:
                for k in range(3):
                    try:
                        p = perturb(spec, cell, base, np.random.default_rng(derive_seed(0, "t", cell, i, k)))
                    except CellError:
                        continue
                    texts.add(p.text)
            texts.update(task_text(spec, goals, base) for _, goals in task_options(spec, base))
            for rule in PROBE_RULES[spec.suite]:
                texts.update(t for t, _, _ in probe_options(spec, base, rule))
    assert len(texts) > 200
    bad = sorted(t for t in texts if t not in space)
    assert not bad, bad[:5]
    assert max(map(len, texts)) <= E.INSTRUCTION_MAX_LENGTH
