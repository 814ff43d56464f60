"""Vectorized rollouts: records, terminal-state scoring, batching invariance, checkpoints, filmstrips."""
import numpy as np
import pytest

from ectlab.eval import instruction_grammar as lang
from ectlab.eval.cells import make_episodes
from ectlab.eval.oracle import parse_instruction
from ectlab.eval.rollout import (RECORD_FIELDS, CheckpointError, RolloutConfig, evaluate, evaluate_checkpoint,
                                 load_policy_checked, read_records, save_filmstrips, write_records)
from ectlab.data.expert import run_expert

MODEL = {"arch": "scripted", "method": "none", "scale": 1, "seed": 0}


class ScriptedPolicy:
    """Deterministic row by row: heads for a point that depends on the instruction and the
    agentview image, closes the gripper when low (so images and texts matter)."""
    H = 6

    def act(self, obs, texts):
        b = len(texts)
        ee = obs["ee_pos"].astype(np.float64)
        img = obs["agentview_rgb"].reshape(b, -1).astype(np.float64).mean(1) / 255.0
        tgt = np.stack([0.1 * np.cos([len(t) for t in texts]), 0.1 * np.sin([len(t) for t in texts]),
                        0.05 + 0.1 * img], axis=1)
        d = np.clip((tgt - ee) / 0.02, -1, 1)
        out = np.zeros((b, self.H, 7))
        out[:, :, :3] = d[:, None, :] * np.linspace(1.0, 0.5, self.H)[None, :, None]
        out[:, :, 6] = np.where(ee[:, 2] < 0.12, 1.0, -1.0)[:, None]
        return out


class ReplayPolicy:
    """Replays recorded expert actions per episode (uses the ``keys`` argument)."""
    H = 12

    def __init__(self, actions, n_exec):
        self.actions, self.n_exec = actions, n_exec

    def act(self, obs, texts, keys=None):
        out = np.zeros((len(texts), self.H, 7))
        out[..., 6] = -1.0
        for j, (key, chunk) in enumerate(keys):
            a = self.actions[key][chunk * self.n_exec:chunk * self.n_exec + self.H]
            out[j, :len(a)] = a
        return out


@pytest.fixture(scope="module")
def episodes():
    return (make_episodes("goal", "goal_01", "id", 1, 0, image_size=32)
            + make_episodes("goal", "goal_01", "task", 1, 0, image_size=32)
            + make_episodes("object", "object_00", "obj", 1, 0, image_size=32))


def test_record_has_every_field(episodes, tmp_path):
    cfg = RolloutConfig(horizon=24, settle_steps=3, n_exec=4, n_envs=3, record_every=5)
    recs = evaluate(ScriptedPolicy(), episodes, cfg, model_info=MODEL)
    assert len(recs) == 3
    for r, e in zip(recs, episodes):
        assert set(RECORD_FIELDS) <= set(r)
        assert (r["suite"], r["task"], r["cell"], r["episode"]) == (e.suite, e.task, e.cell, e.episode)
        assert r["instruction"] == e.instruction and r["arch"] == "scripted" and r["seed"] == 0
        assert r["steps"] == 27 and r["policy_steps"] == 24 and r["n_policy_calls"] == 6   # full horizon, no early stop
        assert len(r["traj"]) == 1 + 27 // 5 + 1 and len(r["traj"][0]) == 4 and len(r["final_ee_pos"]) == 3
        assert isinstance(r["success"], bool) and isinstance(r["source_success"], bool)
    df = read_records(write_records(recs, tmp_path / "r.parquet"))
    assert list(df.columns[:len(RECORD_FIELDS)]) == list(RECORD_FIELDS) and len(df) == 3
    assert list(df["traj"][0][0]) == pytest.approx(recs[0]["traj"][0])


def test_vectorized_and_sequential_records_identical(episodes, monkeypatch, capsys):
    """Also: progress reports (seq: one line per episode, vec: off) change no record.
    Bit-identical across batchings is a fair claim here: ScriptedPolicy computes every row
    on its own (elementwise numpy, no matmul over the batch), so only the runner's batching
    is under test.  A learned policy's rollouts of one episode in different batches agree to
    float precision only (tests/test_mech.py::test_run_injection_and_its_table)."""
    cfg = dict(horizon=30, settle_steps=2, n_exec=5)
    monkeypatch.setenv("ECTLAB_PROGRESS", "1")
    monkeypatch.setenv("ECTLAB_PROGRESS_INTERVAL", "0")
    seq = evaluate(ScriptedPolicy(), episodes, RolloutConfig(n_envs=1, **cfg), model_info=MODEL)
    lines = capsys.readouterr().err.splitlines()
    assert [ln.split("|")[-1].split()[0] for ln in lines if ln.startswith("evaluate scripted/none/s1/seed0:")] \
        == ["0/3", "1/3", "2/3", "3/3"]
    monkeypatch.setenv("ECTLAB_PROGRESS", "0")
    vec = evaluate(ScriptedPolicy(), episodes, RolloutConfig(n_envs=3, **cfg), model_info=MODEL)
    assert capsys.readouterr().err == ""
    two = evaluate(ScriptedPolicy(), episodes, RolloutConfig(n_envs=2, workers=2, **cfg), model_info=MODEL)
    assert seq == vec == two
    assert seq[0]["traj"] != seq[1]["traj"]


def test_terminal_success_and_first_success(episodes):
    """The oracle's actions, replayed open-loop by chunks, solve the episode: scored on the terminal state."""
    acts = {}
    for e in episodes[:2]:
        env = e.make_env(render=False)
        env.reset()
        env.set_state(e.init_state)
        rec = []
        run_expert(env, parse_instruction(e.instruction, lang.layout(e.scene, env)), np.random.default_rng(0), 0.0,
                   on_step=lambda o, a: rec.append(a))
        acts[e.key] = np.array(rec)
    cfg = RolloutConfig(horizon=max(len(a) for a in acts.values()) + 10, settle_steps=0, n_exec=6, n_envs=2)
    r_id, r_task = evaluate(ReplayPolicy(acts, 6), episodes[:2], cfg, model_info=MODEL)
    assert r_id["success"] and r_id["source_success"] and r_id["goal_status"] == [True]
    assert 0 < r_id["first_success_step"] == r_id["steps"] < cfg.horizon   # LIBERO's done: ends at success
    assert r_task["success"] and not r_task["source_success"]          # new task done, source not
    assert r_task["steps"] == r_task["first_success_step"]
    assert r_id["first_close_object"] == "bowl"
    # without early termination the episode runs the whole horizon and the final state is scored
    full = RolloutConfig(horizon=cfg.horizon, settle_steps=0, n_exec=6, n_envs=2, terminate_on_success=False)
    f_id, f_task = evaluate(ReplayPolicy(acts, 6), episodes[:2], full, model_info=MODEL)
    assert f_id["steps"] == f_task["steps"] == cfg.horizon
    assert f_id["first_success_step"] == r_id["first_success_step"] and f_id["success"]


def test_missing_or_corrupt_checkpoint_fails_with_path(tmp_path, episodes):
    missing = tmp_path / "run" / "policy.pt"
    with pytest.raises(CheckpointError, match=str(missing)):
        evaluate_checkpoint(missing, episodes[:1], RolloutConfig(horizon=5))
    corrupt = tmp_path / "bad.pt"
    corrupt.write_bytes(b"\x00garbage" * 10)
    with pytest.raises(CheckpointError, match=str(corrupt)):
        evaluate_checkpoint(corrupt, episodes[:1], RolloutConfig(horizon=5))
    empty = tmp_path / "empty.pt"
    empty.write_bytes(b"")
    with pytest.raises(CheckpointError, match=str(empty)):
        load_policy_checked(empty)

    def loader(p):
        raise KeyError("model")
    with pytest.raises(CheckpointError, match="corrupt|bad.pt"):
        load_policy_checked(corrupt, loader)


def test_filmstrips(tmp_path, episodes):
    from PIL import Image
    paths = save_filmstrips(ScriptedPolicy(), episodes, tmp_path / "film", episode_ids=(0,), n_frames=4,
                            cfg=RolloutConfig(horizon=12, settle_steps=2, n_exec=4, n_envs=2), upscale=2)
    assert len(paths) == 3 and all(p.exists() for p in paths)
    assert Image.open(paths[0]).size == (4 * 32 * 2, 32 * 2)


def test_adapter_with_a_stored_table_rejects_an_unembedded_text():
    """A text missing from the stored embeddings is an error naming it, not a model load."""
    from ectlab.eval.rollout import FlowPolicyAdapter
    ad = FlowPolicyAdapter(policy=None, embeddings={"put the bowl on the plate": np.zeros(384, np.float32)})
    assert ad._lang(["put the bowl on the plate"]).shape == (1, 384)
    with pytest.raises(KeyError, match="'open the drawer'"):
        ad._lang(["put the bowl on the plate", "open the drawer"])
    calls = []
    ad = FlowPolicyAdapter(policy=None, embed=lambda ts: calls.append(ts) or np.ones((len(ts), 384)),
                           embeddings={"a": np.zeros(384, np.float32)})
    assert ad._lang(["a", "b"])[1].sum() == 384 and calls == [["b"]]


@pytest.mark.parametrize("arch", ["prefix", "cross"])
def test_throughput_changes_leave_records_identical(episodes, monkeypatch, arch):
    """The evaluation-throughput changes (issue 22 item 3) change no record, bit for bit, at an
    unchanged batch composition: a random flow policy of each family rolled out with them, and
    with the previous behaviour restored (every control step assembles an observation;
    sampling calls the plain velocity() each Euler step, no per-chunk caching)."""
    import torch

    from ectlab.eval.rollout import FlowPolicyAdapter
    from ectlab.policy import PolicyConfig, make_policy
    from ectlab.policy.base import FlowMatchingPolicy
    from ectlab.sim.env import ManipulationEnv
    torch.manual_seed(0)
    pol = make_policy(PolicyConfig(arch=arch, image_size=32, d_model=32, n_heads=2, vision_channels=(8, 16),
                                   num_inference_steps=3)).eval()

    def embed(texts):
        return np.stack([np.full(384, 0.01 * len(t), dtype=np.float32) for t in texts])
    cfg = RolloutConfig(horizon=16, settle_steps=2, n_exec=4, n_envs=3)
    new = evaluate(FlowPolicyAdapter(pol, embed=embed, seed=3), episodes, cfg, model_info=MODEL)
    step = ManipulationEnv.step
    monkeypatch.setattr(ManipulationEnv, "step", lambda self, a, observe=True: step(self, a))
    monkeypatch.setattr(type(pol), "velocity_fn", FlowMatchingPolicy.velocity_fn)
    old = evaluate(FlowPolicyAdapter(pol, embed=embed, seed=3), episodes, cfg, model_info=MODEL)
    assert new == old
    assert new[0]["traj"] != new[1]["traj"]
