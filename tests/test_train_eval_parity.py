"""Train/eval input parity, both families: one stored demo frame reaches the policy's
observation encoder (``observation_tokens``, which ``encode`` calls in the training loss
and in sampling alike) with the same images, proprio and language embedding whether it
comes through training (``DemoDataset.get_batch`` -> the trainer's loss function) or
through evaluation (the simulator restored to that frame's state, ``env.observe()``, the
lockstep stacking, ``FlowPolicyAdapter.act``).  Training-only augmentations (shift, colour
jitter, camera dropout) are off here: they are meant to differ."""
import h5py
import numpy as np
import pytest
import torch

from ectlab.data.demos import generate_demos
from ectlab.eval.rollout import FlowPolicyAdapter
from ectlab.eval.rollout.lockstep import _stack
from ectlab.io import load_scene
from ectlab.policy import make_policy
from ectlab.policy.config import CAMERA_KEYS
from ectlab.sim.env import ManipulationEnv
from ectlab.training import debug_config
from ectlab.training.dataset import DemoDataset
from ectlab.training.train import make_loss_fn

FRAMES = (0, 37, 90)          # the first frame, one mid-reach, one after the grasp


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    p = tmp_path_factory.mktemp("parity") / "goal_01.hdf5"
    generate_demos(out_path=str(p), suite="goal", task="goal_01", n_demos=1, max_attempts=3, seed=0,
                   layout_noise=0.02, waypoint_noise=0.005, image_size=32, control_hz=20, physics_dt=0.002)
    with h5py.File(p, "r") as f:
        g = f["data/demo_0"]
        instruction = str(g.attrs["instruction"])
        states, scene = g["states"][:], load_scene(g)
        assert len(states) > max(FRAMES)
    rng = np.random.default_rng(0)
    emb = {instruction: rng.normal(size=384).astype(np.float32)}
    return str(p), instruction, states, scene, emb


class Spy:
    """Records what ``observation_tokens`` receives and returns, then calls the real one."""

    def __init__(self, policy):
        self.calls = []
        real = policy.observation_tokens

        def spy(batch):
            out = real(batch)
            self.calls.append({**{k: batch[k].detach().clone() for k in (*CAMERA_KEYS, "proprio", "lang_emb")},
                               "tokens": out.detach().clone()})
            return out
        policy.observation_tokens = spy


@pytest.mark.parametrize("arch", ["prefix", "cross"])
def test_a_demo_frame_reaches_the_policy_the_same_way_in_training_and_evaluation(demo, arch):
    path, instruction, states, scene, emb = demo
    cfg = debug_config(policy={"arch": arch})
    ds = DemoDataset([path], horizon=cfg.policy.horizon, embeddings=emb)
    torch.manual_seed(0)
    policy = make_policy(cfg.policy)
    policy.set_norm_stats(ds.norm_stats())           # as the trainer does
    policy.eval()                                    # no dropout in either path: the inputs are under test
    spy = Spy(policy)
    env = ManipulationEnv(scene, cfg.policy.image_size, 20, 0.002, render=True)
    adapter = FlowPolicyAdapter(policy, embeddings=emb, num_steps=1)
    loss_fn = make_loss_fn(cfg)
    try:
        for t in FRAMES:
            with torch.no_grad():
                loss_fn(policy, ds.get_batch(np.array([t])), torch.Generator().manual_seed(0))
            env.set_state(states[t])
            adapter.act(_stack([env.observe()]), [instruction], keys=[("goal/goal_01/id/0", 0)])
            train, ev = spy.calls[-2], spy.calls[-1]
            for k in CAMERA_KEYS:
                assert train[k].dtype == ev[k].dtype == torch.uint8, k
                assert torch.equal(train[k], ev[k]), (k, t, (train[k].int() - ev[k].int()).abs().max())
            assert train["proprio"].dtype == ev["proprio"].dtype == torch.float32
            assert torch.equal(train["proprio"], ev["proprio"]), (t, train["proprio"] - ev["proprio"])
            assert torch.equal(train["lang_emb"], ev["lang_emb"]), t
            torch.testing.assert_close(train["tokens"], ev["tokens"], rtol=0, atol=1e-6)
    finally:
        env.close()
    assert len(spy.calls) >= 2 * len(FRAMES)
    # the frames differ from one another (the comparison is not between constants)
    first = spy.calls[1]
    assert not torch.equal(first[CAMERA_KEYS[0]], spy.calls[-1][CAMERA_KEYS[0]])
    assert not torch.equal(first["proprio"], spy.calls[-1]["proprio"])
