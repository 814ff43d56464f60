"""RL post-training (ectlab.rl, issue 23): the Flow-Noise likelihood, the PPO pieces, the loop
on a toy MDP with a known optimum, resume, the simulator side and the workflow wiring."""
from __future__ import annotations

import copy
import csv
import math
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch

from ectlab.rl import FlowActorCritic, RLConfig, Rollout, clipped_objective, gae, make_optimizer, ppo_update, run_ppo
from ectlab.rl.toy import SignMDP, toy_policy

REPO = Path(__file__).resolve().parents[1]
TIMING = {"rollout_seconds", "update_seconds", "cpu_seconds"}


def agent_for(pol, **kw) -> FlowActorCritic:
    torch.manual_seed(7)
    return FlowActorCritic(pol, **kw)


def obs_batch(b: int = 3, size: int = 8, seed: int = 0) -> dict:
    g = torch.Generator().manual_seed(seed)
    return {"agentview_rgb": torch.randint(0, 255, (b, size, size, 3), generator=g, dtype=torch.uint8),
            "eye_in_hand_rgb": torch.randint(0, 255, (b, size, size, 3), generator=g, dtype=torch.uint8),
            "proprio": torch.randn(b, 14, generator=g), "lang_emb": torch.randn(b, 384, generator=g)}


# ----------------------------------------------------------------------------- the Flow-Noise chain
@pytest.mark.parametrize("arch", ["prefix", "cross"])
def test_flow_noise_log_prob_matches_a_direct_gaussian_computation(arch):
    ag = agent_for(toy_policy(0, arch=arch), flow_steps=3, noise_scale=0.2, learn_noise=True, noise_max=1.0)
    with torch.no_grad():                        # a different sigma per step and action dimension
        ag.log_sigma.add_(torch.linspace(-0.5, 0.5, ag.log_sigma.numel()).view_as(ag.log_sigma))
    obs = obs_batch()
    g = torch.Generator().manual_seed(1)
    a0 = torch.randn(3, ag.horizon, ag.action_dim, generator=g)
    eps = torch.randn(3, 3, ag.horizon, ag.action_dim, generator=g)
    with torch.no_grad():
        ctx = ag.encode(obs)
        chain, logp_noise = ag.sample(ctx, a0, eps)
        lp = ag.chain_log_prob(ctx, chain)
        # direct: each transition's mean from one velocity call, a diagonal Gaussian per step
        direct = torch.zeros(3, dtype=torch.float64)
        sig = ag.sigma()
        for k in range(3):
            t = torch.full((3,), k / 3)
            mean = chain[:, k] + ag.policy.velocity(ctx, chain[:, k], t) / 3
            dist = torch.distributions.Normal(mean.double(), sig[k].double().expand_as(mean))
            direct += dist.log_prob(chain[:, k + 1].double()).sum((1, 2))
    assert torch.allclose(lp.double(), direct, rtol=1e-5, atol=1e-3)
    assert torch.allclose(logp_noise.sum((1, 2)).double(), direct, rtol=1e-5, atol=1e-3)
    # the chain is a_{k+1} = a_k + v / K + sigma_k eps_k from a_0
    assert torch.equal(chain[:, 0], a0) and chain.shape == (3, 4, ag.horizon, ag.action_dim)


def test_noise_free_chain_is_the_imitation_policys_euler_ode():
    pol = toy_policy(0)
    ag = agent_for(pol, flow_steps=3)
    obs = obs_batch()
    a0 = torch.randn(3, ag.horizon, ag.action_dim, generator=torch.Generator().manual_seed(2))
    with torch.no_grad():
        chain = ag.sample_chain(ag.encode(obs), a0, torch.zeros(3, 3, ag.horizon, ag.action_dim))
    ode = pol.sample_actions(obs, num_steps=3, noise=a0, normalized=True)
    assert torch.allclose(chain[:, -1], ode, atol=1e-6)
    assert torch.allclose(ag.actions(chain), pol.sample_actions(obs, num_steps=3, noise=a0), atol=1e-6)


def test_value_head_starts_at_zero_and_reads_a_detached_context_by_default():
    ag = agent_for(toy_policy(0))
    ctx = ag.encode(obs_batch())
    v = ag.value(ctx)
    assert torch.equal(v, torch.zeros(3))
    (v.sum() + ag.value_head.mlp[-1].bias.sum()).backward()
    assert all(p.grad is None for p in ag.policy.parameters())


# ----------------------------------------------------------------------------- PPO pieces
def test_gae_against_hand_computed_values():
    r = torch.tensor([0.0, 0.0, 1.0, 0.0, 1.0])
    v = torch.tensor([0.5, 0.6, 0.7, 0.2, 0.3])
    d = torch.tensor([0.0, 0.0, 1.0, 0.0, 0.0])         # episode 1 ends at t=2; episode 2 is cut after t=4
    adv, ret = gae(r, v, d, gamma=0.9, lam=0.8, last_value=0.4)
    # episode 1: delta2 = 1 - .7 = .3; delta1 = .9*.7 - .6 = .03; delta0 = .9*.6 - .5 = .04
    # episode 2: delta4 = 1 + .9*.4 - .3 = 1.06; delta3 = .9*.3 - .2 = .07;  gamma*lam = .72
    expect = [0.04 + 0.72 * (0.03 + 0.72 * 0.3), 0.03 + 0.72 * 0.3, 0.3, 0.07 + 0.72 * 1.06, 1.06]
    assert adv.tolist() == pytest.approx(expect, abs=1e-6)
    assert ret.tolist() == pytest.approx([e + x for e, x in zip(expect, v.tolist())], abs=1e-6)
    # lambda = 1: the discounted return (bootstrapped) minus V
    adv1, ret1 = gae(r, v, d, gamma=0.9, lam=1.0, last_value=0.4)
    assert ret1.tolist() == pytest.approx([0.81, 0.9, 1.0, 0.9 * (1 + 0.9 * 0.4), 1 + 0.9 * 0.4], abs=1e-6)


def test_clipped_objective_matches_a_hand_computation():
    ratio = torch.tensor([0.5, 1.0, 1.5, 1.1])
    adv = torch.tensor([1.0, -1.0, 1.0, -2.0])
    loss, info = clipped_objective(ratio.log(), adv, clip=0.2)
    # min(r A, clip(r) A): .5 (unclipped is smaller), -1, 1.2 (clipped), -2.2 -> mean -.375
    assert float(loss) == pytest.approx(0.375, abs=1e-6)
    assert info["clip_frac"] == pytest.approx(0.5)
    assert info["approx_kl"] == pytest.approx(float(((ratio - 1) - ratio.log()).mean()), abs=1e-7)
    # per-entry ratios: the advantage broadcasts over the entries, the loss is their mean
    lr = torch.stack([ratio.log(), torch.zeros(4)], 1)[:, :, None]        # (4, 2, 1)
    loss2, _ = clipped_objective(lr, adv, clip=0.2)
    assert float(loss2) == pytest.approx((0.375 - float(adv.mean())) / 2, abs=1e-6)


@pytest.mark.parametrize("level", ["chunk", "dim"])
def test_ratio_is_one_at_the_first_epoch(level):
    ag = agent_for(toy_policy(0), noise_scale=0.2)
    cfg = RLConfig(n_envs=8, ppo_epochs=2, minibatch=8, lr=1e-3, noise_scale=0.2, ratio_level=level)
    ro = SignMDP(n_envs=8, horizon=2)(ag, 0)
    stats = ppo_update(ag, make_optimizer(ag, cfg), ro, cfg, torch.Generator().manual_seed(0))
    assert stats["first_ratio_max_dev"] < 1e-4
    assert stats["approx_kl"] > 0                          # later minibatches see a moved policy


@pytest.mark.parametrize("entries", ["executed", "all"])
def test_executed_entries_leave_the_unexecuted_log_probs_out_of_the_update(entries):
    """logp_entries=executed: the ratio reads only the n_exec executed chunk entries, so the stored
    log-probabilities of the H - n_exec entries that never act do not change the update."""
    pol = toy_policy(0)                                                     # horizon 4
    cfg = RLConfig(n_envs=8, n_exec=2, ppo_epochs=2, minibatch=8, lr=1e-3, noise_scale=0.2, logp_entries=entries)
    ro = SignMDP(n_envs=8, horizon=2, n_exec=2)(agent_for(pol, noise_scale=0.2), 0)
    shifted = copy.copy(ro)
    shifted.logp_dims = ro.logp_dims.clone()
    shifted.logp_dims[:, 2:] += 0.5                                         # only the unexecuted entries
    out = []
    for r in (ro, shifted):
        ag = agent_for(copy.deepcopy(pol), noise_scale=0.2)
        stats = ppo_update(ag, make_optimizer(ag, cfg), r, cfg, torch.Generator().manual_seed(0))
        out.append((ag.policy.state_dict(), stats))
    same = all(torch.equal(out[0][0][k], out[1][0][k]) for k in out[0][0])
    assert same == (entries == "executed")
    assert (out[0][1]["first_ratio_max_dev"] < 1e-4) and ((out[1][1]["first_ratio_max_dev"] < 1e-4)
                                                          == (entries == "executed"))
    ag = agent_for(copy.deepcopy(pol), noise_scale=0.2)
    assert float(ag.entropy(2)) == pytest.approx(float(ag.entropy()) / 2)   # H = 4 entries, 2 executed


@pytest.mark.parametrize("desired, grows", [(1e3, True), (1e-12, False)])
def test_adaptive_lr_follows_the_kl(desired, grows):
    """lr_schedule=adaptive (rsl_rl's rule): x1.5 after each step (but an update's first) whose KL is
    under desired / 2, / 1.5 when over 2 desired, within [lr_min, lr_max]; kept in the optimiser."""
    ag = agent_for(toy_policy(0), noise_scale=0.2)
    cfg = RLConfig(n_envs=16, ppo_epochs=1, minibatch=4, lr=1e-4, lr_min=1e-5, lr_max=2e-4, noise_scale=0.2,
                   lr_schedule="adaptive", desired_kl=desired)
    ro = SignMDP(n_envs=16, horizon=1)(ag, 0)
    opt = make_optimizer(ag, cfg)
    stats = ppo_update(ag, opt, ro, cfg, torch.Generator().manual_seed(0))
    assert stats["optimizer_steps"] == 4
    f = 1.5 if grows else 1 / 1.5                      # step 0's KL is 0 by construction: no change after it
    rates = [min(max(1e-4 * f ** k, 1e-5), 2e-4) for k in (0, 0, 1, 2)]     # the rate of each of the 4 steps
    assert stats["policy_lr_mean"] == pytest.approx(sum(rates[:4]) / 4)
    pol = next(g for g in opt.param_groups if g["name"] == "policy")
    final = min(max(1e-4 * (1.5 if grows else 1 / 1.5) ** 3, 1e-5), 2e-4)
    assert pol["adaptive_lr"] == pytest.approx(final) and pol["lr"] == pytest.approx(final)
    ppo_update(ag, opt, ro, cfg, torch.Generator().manual_seed(1))          # the next update starts there
    assert pol["adaptive_lr"] == pytest.approx(2e-4 if grows else 1e-5)


def test_zero_policy_learning_rate_leaves_the_policy_bit_identical(tmp_path):
    ag = agent_for(toy_policy(0), noise_scale=0.2)
    before = copy.deepcopy(ag.policy.state_dict())
    vh = copy.deepcopy(ag.value_head.state_dict())
    cfg = RLConfig(n_envs=8, updates=2, ppo_epochs=2, minibatch=8, lr=0.0, noise_scale=0.2, final_rollout=False)
    run_ppo(ag, SignMDP(n_envs=8, horizon=2), cfg, tmp_path, log=None)
    after = ag.policy.state_dict()
    assert all(torch.equal(before[k], after[k]) for k in before)
    assert any(not torch.equal(vh[k], v) for k, v in ag.value_head.state_dict().items())   # the critic learned


# ----------------------------------------------------------------------------- the loop
def curve(path) -> list[dict]:
    with open(Path(path) / "curve.csv") as f:
        return list(csv.DictReader(f))


def test_ppo_improves_the_reward_of_a_toy_bandit_with_a_known_optimum(tmp_path):
    """One-step bandit: success iff the executed chunk's mean is > 0 (optimum: always).  The
    start is an instruction-blind imitation policy emitting the zero chunk (success ~ 1/2)."""
    ag = agent_for(toy_policy(0, imitation_steps=100), noise_scale=0.2)
    cfg = RLConfig(n_envs=32, updates=10, ppo_epochs=4, minibatch=32, lr=1e-3, value_lr=1e-3, noise_scale=0.2,
                   ratio_level="dim")
    s = run_ppo(ag, SignMDP(n_envs=32, horizon=1, margin=0.0, signs=(1.0, 1.0)), cfg, tmp_path, log=None)
    rows = curve(tmp_path)
    rate = [float(r["success_rate"]) for r in rows]
    assert len(rows) == 11 and rows[-1]["update"] == "10" and rows[-1]["pg_loss"] == ""    # final rollout row
    assert rate[0] < 0.6 and np.mean(rate[-3:]) >= 0.8 and rate[-1] - rate[0] >= 0.4, rate
    assert s["finished"] and s["first_success"] == rate[0] and s["last_success"] == rate[-1]


@pytest.mark.parametrize("schedule", ["fixed", "adaptive"])
def test_resume_at_an_update_boundary_gives_identical_weights(tmp_path, schedule):
    def fresh():
        return agent_for(toy_policy(3), noise_scale=0.2, learn_noise=True)

    cfg = RLConfig(n_envs=8, updates=3, ppo_epochs=2, minibatch=8, lr=1e-3, noise_scale=0.2, learn_noise=True,
                   lr_schedule=schedule, desired_kl=1e-4)
    env = SignMDP(n_envs=8, horizon=2)
    a = fresh()
    run_ppo(a, env, cfg, tmp_path / "a", log=None)
    b = fresh()
    s1 = run_ppo(b, env, cfg, tmp_path / "b", max_updates=1, log=None)       # stopped (killed) after update 1
    assert s1["end_update"] == 1 and not s1["finished"]
    b2 = fresh()                                                              # a new process: start weights again
    s2 = run_ppo(b2, env, cfg, tmp_path / "b", log=None)
    assert s2["start_update"] == 1 and s2["finished"]
    for x, y in ((a.policy, b2.policy), (a.value_head, b2.value_head)):
        sa, sb = x.state_dict(), y.state_dict()
        assert all(torch.equal(sa[k], sb[k]) for k in sa)
    assert torch.equal(a.log_sigma, b2.log_sigma)
    ra, rb = curve(tmp_path / "a"), curve(tmp_path / "b")
    assert [{k: v for k, v in r.items() if k not in TIMING} for r in ra] == \
        [{k: v for k, v in r.items() if k not in TIMING} for r in rb]
    # another config does not resume (it starts from the imitation weights)
    s3 = run_ppo(fresh(), env, RLConfig(**{**cfg.to_dict(), "clip": 0.1}), tmp_path / "b", max_updates=1, log=None)
    assert s3["start_update"] == 0 and "clip" in s3["fresh_reason"]


def test_rl_checkpoint_is_a_policy_checkpoint(tmp_path):
    from ectlab.training.checkpoint import load_checkpoint, load_policy
    ag = agent_for(toy_policy(0), noise_scale=0.2)
    cfg = RLConfig(n_envs=4, updates=1, ppo_epochs=1, minibatch=4, lr=1e-3, noise_scale=0.2, eval_num_steps=3,
                   final_rollout=False)
    run_ppo(ag, SignMDP(n_envs=4, horizon=1), cfg, tmp_path, log=None)
    p = load_policy(tmp_path / "policy.pt")
    assert p.cfg.num_inference_steps == 3
    assert all(torch.equal(v, ag.policy.state_dict()[k]) for k, v in p.state_dict().items())
    ck = load_checkpoint(tmp_path / "policy.pt")
    assert ck["format"] == "ectlab.policy/1" and ck["ema"] is None and ck["step"] == 1
    assert ck["extra"]["rl"]["finished"] and ck["extra"]["rl"]["config"] == cfg.to_dict()


# ----------------------------------------------------------------------------- the simulator side
def test_rl_scenes_are_never_stored_evaluation_scenes():
    from ectlab.eval.cells import base_scene
    from ectlab.rl.rollouts import reserved_scene_seeds, rl_scene_seed
    from ectlab.tasks.suites import get_task
    res = reserved_scene_seeds(0, "spatial", "spatial_00", 5)
    assert len(res) == 5 * 8
    first = rl_scene_seed(0, 0, "spatial", "spatial_00", 3, set())
    assert rl_scene_seed(0, 0, "spatial", "spatial_00", 3, {first}) != first        # a collision is redrawn
    seeds = {rl_scene_seed(0, 0, "spatial", "spatial_00", i, res) for i in range(500)}
    assert not seeds & res and len(seeds) == 500
    spec = get_task("spatial", "spatial_00")
    stored = {base_scene(spec, 0, i).to_json() for i in range(5)}
    from ectlab.tasks.spec import sample_scene
    drawn = {sample_scene(spec, np.random.default_rng(s)).to_json() for s in list(seeds)[:20]}
    assert not drawn & stored


def test_sim_collector_records_chunk_transitions(tmp_path):
    from ectlab.rl.rollouts import SimCollector
    from ectlab.tasks.suites import get_task
    from ectlab.training.config import debug_config
    from ectlab.policy import make_policy
    torch.manual_seed(0)
    pol = make_policy(debug_config().policy)                 # 32 px, horizon 4
    ag = agent_for(pol, flow_steps=2, noise_scale=0.1)
    cfg = RLConfig(n_envs=2, rollout_epochs=1, rollout_steps=8, n_exec=4, flow_steps=2, reserved_episodes=2)
    task = ("spatial", "spatial_00")
    emb = {get_task(*task).instruction: np.ones(384, dtype=np.float32)}
    col = SimCollector(cfg, [task], emb, master_seed=0, image_size=32)
    try:
        eps = col.episodes(0)
        ro = col(ag, 0)
        ro2 = col(ag, 0)
    finally:
        col.close()
    assert [e.cell for e in eps] == ["id", "id"] and [e.episode for e in eps] == [0, 1]
    assert all(e.instruction == get_task(*task).instruction for e in eps)
    assert len(ro) == 4 and ro.chains.shape == (4, 3, 4, 7)                  # 2 episodes x 2 chunks of 4 steps
    assert ro.dones.tolist() == [0.0, 1.0, 0.0, 1.0] and ro.rewards.sum() == ro.stats["successes"]
    assert ro.stats["episodes"] == 2 and ro.obs["agentview_rgb"].dtype == torch.uint8
    assert torch.equal(ro.chains, ro2.chains)                                # seeded per (update, episode, chunk)
    with torch.no_grad():
        lp = ag.chain_log_prob(ag.encode(ro.obs), ro.chains)
    assert torch.allclose(lp, ro.logp, atol=1e-3)


# ----------------------------------------------------------------------------- report and workflow
def _records(method, rates, n=20, stage_cells=("id", "swap")):
    rows = []
    for cell, rate in zip(stage_cells, rates):
        for i in range(n):
            rows.append({"arch": "prefix", "method": method, "scale": 100, "seed": 0, "suite": "spatial",
                         "task": "spatial_00", "cell": cell, "episode": i, "success": i < rate * n})
    return pd.DataFrame(rows)


def test_pirl_table_before_and_after_with_intervals(tmp_path):
    from ectlab.report.pirl import pirl_display, pirl_table, rl_curves_figure
    from ectlab.stats import newcombe, wilson
    before = pd.concat([_records("standard", [0.5, 0.2]), _records("ect_data", [0.6, 0.4])])
    after = _records("standard", [0.8, 0.25])
    t = pirl_table(before, after).set_index(["method", "stage", "cell"])
    assert set(t.index.get_level_values(0)) == {"standard"}                  # only models with RL records
    r = t.loc[("standard", "rl", "id")]
    p, lo, hi = wilson(16, 20)
    assert (r.k, r.n, r.rate) == (16, 20, 0.8) and r.lo == pytest.approx(lo, abs=1e-4)
    d, dlo, dhi = newcombe(16, 20, 10, 20)
    assert r.delta == pytest.approx(0.3) and (r.delta_lo, r.delta_hi) == pytest.approx((dlo, dhi), abs=1e-4)
    assert math.isnan(t.loc[("standard", "imitation", "id")].delta)
    disp = pirl_display(pirl_table(before, after))
    assert list(disp["Model"]) == ["Standard", "Standard, then RL"] and list(disp.columns[-2:]) == ["ID", "Swap"]
    c = tmp_path / "curve.csv"
    c.write_text("update,episodes,successes,success_rate\n0,10,5,0.5\n1,10,8,0.8\n")
    df = rl_curves_figure([str(c)], [("prefix", "standard", 100, 0)], tmp_path / "curves.png")
    assert (tmp_path / "curves.png").stat().st_size > 0 and list(df.successes) == [5, 8]


def test_rl_config_block_is_validated():
    from ectlab.config import ConfigError, validate_config
    cfg = validate_config({})
    assert cfg["rl"]["flow_steps"] == 3 and cfg["rl"]["n_exec"] is None
    assert RLConfig.from_block({**cfg["rl"], "n_exec": 8}).episodes_per_update == 40
    from ectlab.config import rl_arm_problems
    bad = validate_config({"rl": {"arms": [{"arch": "cross", "method": "ect_loss", "seeds": [0]}]}})
    assert re.search("rl.arms.*cross/ect_loss/s100/seed0.*not in training.grid", rl_arm_problems(bad)[0])
    assert rl_arm_problems(cfg) == []
    # a grid without the RL arms is still a valid config: only planning RL jobs checks them
    validate_config({"training": {"grid": [{"arch": "prefix", "method": "standard", "scale": 50, "seeds": [0]}]}})
    with pytest.raises(ConfigError, match="rl.nenvs': unknown key"):
        validate_config({"rl": {"nenvs": 4}})
    with pytest.raises(ConfigError, match="rl.noise_scale"):
        validate_config({"rl": {"noise_scale": 0.9}})


def test_rl_training_closure_holds_no_report_or_mech_module():
    from ectlab.run.code_digest import _module_name, module_closure
    mods = {_module_name(f) for f in module_closure(REPO / "workflow" / "scripts" / "rl_train.py")}
    assert {"ectlab.rl.loop", "ectlab.rl.rollouts", "ectlab.eval.rollout.lockstep", "ectlab.policy.prefix"} <= mods
    assert not [m for m in mods if m.startswith(("ectlab.report", "ectlab.mech", "ectlab.eval.labels",
                                                 "ectlab.eval.probes", "ectlab.layout_study"))]


def test_dry_run_plans_the_rl_jobs_and_all_leaves_them_out(tmp_path):
    from conftest import require_snakemake
    exe = require_snakemake()                # skipped without snakemake; a failure under CI
    for item in ("Snakefile", "workflow", "config"):
        (shutil.copytree if (REPO / item).is_dir() else shutil.copy)(REPO / item, tmp_path / item)
    res = subprocess.run([exe, "-n", "rl", "--configfile", "config/smoke.yaml"], cwd=tmp_path, capture_output=True,
                         text=True, timeout=300)
    out = res.stdout + res.stderr
    assert res.returncode == 0, out
    counts = dict(re.findall(r"^(rl\w*)\s+(\d+)$", out, re.M))
    # three arms (prefix Standard, ECT data, ECT data + ECT loss), four smoke suites
    assert counts == {"rl_train": "3", "rl_start_curve": "3", "rl_evaluate": "12", "rl_table": "1",
                      "rl_training_table": "1", "rl_curves": "1", "rl": "1"}, counts
    for m in ("standard", "ect_data", "ect_loss"):
        assert f"results/models/prefix/{m}/s100/seed0/policy.pt" in out
        assert f"results/rl/models/prefix/{m}/s100/seed0/policy.pt" in out
    snakefile = (REPO / "Snakefile").read_text()
    all_rule = snakefile[snakefile.index("rule all:"):snakefile.index("default_target")]
    assert "rule all:" in all_rule and not re.search(r"\brl_|results/rl/|rules\.rl\b", all_rule)


# ----------------------------------------------------------------------------- the paired start curve
def test_start_curve_is_the_frozen_start_on_the_same_episodes_and_resumes(tmp_path):
    from ectlab.rl.loop import run_start_curve
    cfg = RLConfig(n_envs=16, updates=3, ppo_epochs=2, minibatch=16, lr=1e-3, noise_scale=0.2)
    env = SignMDP(n_envs=16, horizon=2)
    rl_agent = agent_for(toy_policy(0), noise_scale=0.2)
    run_ppo(rl_agent, env, cfg, tmp_path / "rl", log=None)
    start = agent_for(toy_policy(0), noise_scale=0.2)
    before = copy.deepcopy(start.policy.state_dict())
    rows = run_start_curve(start, env, cfg, tmp_path / "s", start_info={"sha256": "x"}, log=None)
    assert all(torch.equal(before[k], v) for k, v in start.policy.state_dict().items())   # frozen
    with open(tmp_path / "s" / "start_curve.csv") as f:
        written = list(csv.DictReader(f))
    assert [r["update"] for r in written] == ["0", "1", "2", "3"] and len(rows) == 4
    rl_rows = curve(tmp_path / "rl")
    # update 0 is the same rollout in both curves: the same episodes, the same noise, the same weights
    assert written[0]["outcomes"] == rl_rows[0]["outcomes"] and len(written[0]["outcomes"]) == 16
    # every later update is the frozen start: rolling it out again gives the same outcomes
    assert all(r["outcomes"] == env(start, u).stats["outcomes"] for u, r in enumerate(written))
    # resume: a partial file under the same settings is continued, not redone
    part = tmp_path / "s" / "start_curve.csv"
    lines = part.read_text().splitlines(keepends=True)
    part.write_text("".join(lines[:3]))                      # header + updates 0, 1
    seen = []
    counting = lambda agent, u: (seen.append(u), env(agent, u))[1]   # noqa: E731
    again = run_start_curve(start, counting, cfg, tmp_path / "s", start_info={"sha256": "x"}, log=None)
    assert seen == [2, 3] and [r["outcomes"] for r in again] == [r["outcomes"] for r in written]
    # other rollout settings (or another start) start afresh; a learning rate does not matter
    seen.clear()
    run_start_curve(start, counting, RLConfig(**{**cfg.to_dict(), "lr": 0.5}), tmp_path / "s",
                    start_info={"sha256": "x"}, log=None)
    assert seen == []
    run_start_curve(start, counting, RLConfig(**{**cfg.to_dict(), "noise_scale": 0.3}), tmp_path / "s",
                    start_info={"sha256": "x"}, log=None)
    assert seen == [0, 1, 2, 3]


def test_start_curve_stops_at_max_updates_and_a_later_call_goes_on(tmp_path):
    from ectlab.rl.loop import run_start_curve
    cfg = RLConfig(n_envs=16, updates=3, ppo_epochs=2, minibatch=16, lr=1e-3, noise_scale=0.2)
    env = SignMDP(n_envs=16, horizon=2)
    start = agent_for(toy_policy(0), noise_scale=0.2)
    full = run_start_curve(start, env, cfg, tmp_path / "full", log=None)
    seen = []
    counting = lambda agent, u: (seen.append(u), env(agent, u))[1]   # noqa: E731
    part = run_start_curve(start, counting, cfg, tmp_path / "s", log=None, max_updates=2)
    assert seen == [0, 1] and len(part) == 2
    rest = run_start_curve(start, counting, cfg, tmp_path / "s", log=None)
    assert seen == [0, 1, 2, 3]
    assert [r["outcomes"] for r in rest] == [r["outcomes"] for r in full]


def _curve_file(path, outcomes: list[str]) -> str:
    rows = [{"update": u, "episodes": len(o), "successes": o.count("1"), "success_rate": o.count("1") / len(o),
             "outcomes": o} for u, o in enumerate(outcomes)]
    pd.DataFrame(rows).to_csv(path, index=False)
    return str(path)


def test_rl_training_table_pairs_the_episodes_of_the_later_half(tmp_path):
    from scipy.stats import binomtest

    from ectlab.report.pirl import rl_training_table, write_rl_training_table
    from ectlab.stats import newcombe_paired, wilson
    # updates 0..4: the later half is updates 2, 3, 4 (ceil(4/2) = 2); leading zeros must survive
    rl = _curve_file(tmp_path / "rl.csv", ["0000", "0101", "1111", "0111", "1101"])
    st = _curve_file(tmp_path / "st.csv", ["0000", "0000", "0110", "0011", "0001"])
    t = rl_training_table([rl], [st], [("prefix", "standard", 100, 0)])
    r = t.iloc[0]
    assert (r.from_update, r.updates, r.n, r.k_rl, r.k_start) == (2, 4, 12, 10, 5)
    # discordant: RL only 1111/0110 -> 2, 0111/0011 -> 1, 1101/0001 -> 2; start only: none
    assert (r.rl_only, r.start_only) == (5, 0)
    assert r.mcnemar_p == pytest.approx(binomtest(5, 5, 0.5).pvalue, abs=1e-4)     # 0.0625
    assert (r.rate_rl, r.lo_rl, r.hi_rl) == pytest.approx(wilson(10, 12), abs=1e-4)
    x = np.array([c == "1" for c in "1111" "0111" "1101"])
    y = np.array([c == "1" for c in "0110" "0011" "0001"])
    assert (r.delta, r.delta_lo, r.delta_hi) == pytest.approx(newcombe_paired(x, y), abs=1e-4)
    out = {e: str(tmp_path / f"t.{e}") for e in ("csv", "md", "tex")}
    write_rl_training_table([rl], [st], [("prefix", "standard", 100, 0)], out["csv"], out["md"], out["tex"])
    assert "5 / 0" in Path(out["md"]).read_text() and "0.062" in Path(out["md"]).read_text()
    bad = _curve_file(tmp_path / "bad.csv", ["0000", "0101", "1111", "0111"])
    with pytest.raises(ValueError, match="different updates"):
        rl_training_table([rl], [bad], [("prefix", "standard", 100, 0)])
