"""Faults provoked for real: policies whose actions the simulator cannot execute (NaN, inf,
the wrong shape) stop the rollout with an error naming the policy, the episode and the
step, by every path a policy takes to the env (the external command line, the external
factory in process, an ectlab checkpoint through the evaluate job's function), and leave
no records behind; the image-size check of the in-process adapter."""
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from ectlab.eval import external as X
from ectlab.eval.cells import load_episodes, make_episodes, save_episodes
from ectlab.eval.rollout import FlowPolicyAdapter, PolicyActionError, RolloutConfig, evaluate

TESTS = Path(__file__).resolve().parent
FAULTY = "faulty_policies:faulty_policy"


@pytest.fixture(scope="module")
def episode_file(tmp_path_factory):
    p = tmp_path_factory.mktemp("faults") / "id.hdf5"
    save_episodes(p, make_episodes("goal", "goal_01", "id", 2, 0, image_size=32))
    return str(p)


def test_a_nan_policy_through_the_command_line_exits_non_zero_naming_the_step(episode_file, tmp_path):
    """The issue's reproduction: before the check this ran every episode to the end
    (MuJoCo: "Nan, Inf or huge value in CTRL") and exited 0 with ordinary failures."""
    out = tmp_path / "nan.parquet"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(TESTS), *sys.path])}
    res = subprocess.run([sys.executable, "-m", "ectlab.eval.external", "--policy", FAULTY, "--kwargs",
                          '{"fault": "nan", "bad_chunk": 2, "bad_episode": "goal/goal_01/id/1"}',
                          "--episodes", episode_file, "--out", str(out), "--name", "nanpol", "--n-envs", "2"],
                         env=env, capture_output=True, text=True, timeout=600)
    assert res.returncode == 1, res.stdout + res.stderr
    err = res.stderr
    assert "policy FaultyPolicy (external/nanpol/s100/seed0)" in err, err
    # chunks of 4 actions, n_exec 8: chunk 2 would have started at policy step 8
    assert "episode goal/goal_01/id/1, chunk 2 (policy step 8)" in err, err
    assert "non-finite action value nan (chunk row 1, action dimension 2)" in err, err
    assert "Traceback" not in err and not out.exists()
    assert "Nan, Inf or huge value" not in res.stdout + err     # stopped before MuJoCo saw it


@pytest.mark.parametrize("kw, match", [
    ({"fault": "inf", "bad_chunk": 1}, r"episode goal/goal_01/id/0, chunk 1 \(policy step 4\): "
                                       r"non-finite action value inf"),
    ({"fault": "action_dim", "bad_chunk": 0}, r"episode goal/goal_01/id/0, chunk 0 \(policy step 0\) \(batch of 2\)"
                                              r": act\(\) returned actions of shape \(2, 4, 6\), expected \(B=2, H>=1, 7\)"),
    ({"fault": "batch", "bad_chunk": 3}, r"chunk 3 \(policy step 12\) \(batch of 2\): act\(\) returned actions of "
                                         r"shape \(1, 4, 7\)"),
    ({"fault": "no_horizon", "bad_chunk": 0}, r"shape \(2, 0, 7\)"),
])
def test_bad_actions_through_the_external_factory_stop_the_run(episode_file, tmp_path, kw, match):
    out = tmp_path / "bad.parquet"
    with pytest.raises(PolicyActionError, match=r"policy FaultyPolicy \(external/bad/s100/seed0\) at .*" + match):
        X.evaluate_external(policy=FAULTY, kwargs=kw, name="bad", episode_files=[episode_file], out_path=str(out),
                            n_envs=2, horizon=40)
    assert not out.exists()


def test_non_numeric_actions_are_named():
    class Words:
        def act(self, obs, texts):
            return [["left"] * 7] * len(texts)
    eps = make_episodes("goal", "goal_01", "id", 1, 0, image_size=32)
    with pytest.raises(PolicyActionError, match=r"policy Words at episode goal/goal_01/id/0, chunk 0 "
                                                r"\(policy step 0\): act\(\) returned list, not a numeric array"):
        evaluate(Words(), eps, RolloutConfig(horizon=8, n_envs=1))


def _diverged_checkpoint(d: Path) -> Path:
    """An ectlab checkpoint whose weights went NaN (a diverged run that was saved anyway)."""
    import torch

    from ectlab.policy import make_policy
    from ectlab.training import debug_config
    cfg = debug_config().policy
    torch.manual_seed(0)
    net = make_policy(cfg)
    state = net.state_dict()
    for k, v in state.items():
        if v.is_floating_point() and "action_out" in k:
            v.fill_(float("nan"))
    assert any(torch.isnan(v).any() for v in state.values() if v.is_floating_point()), sorted(state)
    torch.save({"policy_config": cfg.to_dict(), "model": state, "ema": None}, d / "policy.pt")
    return d / "policy.pt"


def _embeddings(path: Path, texts) -> Path:
    texts = sorted(set(texts))
    np.savez(path, texts=np.array(texts, dtype=np.str_),
             embeddings=np.random.default_rng(0).normal(size=(len(texts), 384)).astype(np.float32))
    return path


def test_a_diverged_checkpoint_through_the_evaluate_job_stops_at_its_first_chunk(episode_file, tmp_path):
    from ectlab.eval.pipeline import evaluate_model
    ckpt = _diverged_checkpoint(tmp_path)
    emb = _embeddings(tmp_path / "emb.npz", [e.instruction for e in load_episodes(episode_file)])
    out = tmp_path / "eval.parquet"
    with pytest.raises(PolicyActionError, match=r"policy FlowPolicyAdapter \(prefix/standard/s100/seed0\) at "
                                                r"episode goal/goal_01/id/0, chunk 0 \(policy step 0\): "
                                                r"non-finite action value nan"):
        evaluate_model(policy_path=str(ckpt), episode_files=[episode_file], embeddings=str(emb), out_path=str(out),
                       model_info={"arch": "prefix", "method": "standard", "scale": 100, "seed": 0}, n_envs=2,
                       n_exec=4, settle_steps=2, horizon=16, torch_threads=1, seed=0)
    assert not out.exists()


def test_the_adapter_names_an_image_size_mismatch(episode_file):
    import torch

    from ectlab.policy import make_policy
    from ectlab.training import debug_config
    cfg = debug_config().policy                         # 32 px
    torch.manual_seed(0)
    eps = load_episodes(episode_file)
    adapter = FlowPolicyAdapter(make_policy(cfg).eval(), embeddings={e.instruction: np.zeros(384, np.float32)
                                                                     for e in eps})
    with pytest.raises(ValueError, match=r"policy expects 32px images, the env renders 48px; "
                                         r"set RolloutConfig.image_size=32"):
        evaluate(adapter, eps, RolloutConfig(horizon=8, n_envs=2, image_size=48))
    recs = evaluate(adapter, eps, RolloutConfig(horizon=4, n_exec=4, n_envs=2, image_size=32))   # the fix it names
    assert [r["policy_steps"] for r in recs] == [4, 4]
