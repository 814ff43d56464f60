"""Bring-your-own-policy interface: factory specs, the two reference policies through it,
records like ectlab's own models."""
import numpy as np
import pytest

from ectlab.eval import external as X
from ectlab.eval.cells import make_episodes, save_episodes
from ectlab.eval.rollout import read_records


@pytest.fixture(scope="module")
def episode_files(tmp_path_factory):
    d = tmp_path_factory.mktemp("ext")
    out = []
    for cell in ("id", "swap", "task"):
        p = d / f"{cell}.hdf5"
        save_episodes(p, make_episodes("goal", "goal_01", cell, 2, 0, image_size=32))
        out.append(str(p))
    return out


def test_oracle_through_the_interface_solves_every_cell(episode_files, tmp_path):
    res = X.evaluate_external(policy="ectlab.eval.external:oracle_policy", kwargs={}, name="oracle",
                              episode_files=episode_files, out_path=str(tmp_path / "o.parquet"), n_envs=3,
                              horizon=260)
    rec = read_records(tmp_path / "o.parquet")
    assert res["episodes"] == 6 and rec.success.all()
    assert set(rec.arch) == {"external"} and set(rec.method) == {"oracle"}
    t = X.external_table([tmp_path / "o.parquet"])
    assert list(t.cell) == ["id", "swap", "task"] and (t.rate == 1.0).all() and (t.retrieval_like == 0).all()


def test_a_do_nothing_policy_scores_zero_and_collapses(episode_files, tmp_path):
    X.evaluate_external(policy="ectlab.eval.scripted:ScriptedPolicy", kwargs={"plans": {}}, name="still",
                        episode_files=episode_files[:1], out_path=str(tmp_path / "z.parquet"), n_envs=2, horizon=40)
    rec = read_records(tmp_path / "z.parquet")
    assert not rec.success.any()
    from ectlab.eval.choice_labels import record_choices
    assert {record_choices(r)["choice_label"] for r in rec.to_dict("records")} == {"collapse"}


def test_replay_policy_matches_the_replay_reference(episode_files, tmp_path):
    from ectlab.data.demos import generate_demos
    from ectlab.eval.cells import load_episodes
    from ectlab.eval.replay import NearestDemoReplay, load_demo_bank
    from ectlab.eval.rollout import RolloutConfig, evaluate
    demo = tmp_path / "goal_01.hdf5"
    generate_demos(out_path=str(demo), suite="goal", task="goal_01", n_demos=2, max_attempts=6, seed=0,
                   layout_noise=0.02, waypoint_noise=0.005, image_size=32, control_hz=20, physics_dt=0.002)
    eps = [e for p in episode_files for e in load_episodes(p)]
    rng = np.random.default_rng(0)
    emb = {t: rng.normal(size=384).astype(np.float32)
           for t in {e.instruction for e in eps} | {"put the bowl on the plate"}}
    texts = sorted(emb)                     # the save_embeddings() layout, random vectors
    np.savez(tmp_path / "emb.npz", texts=np.array(texts, dtype=np.str_), embeddings=np.stack([emb[t] for t in texts]))
    X.evaluate_external(policy="ectlab.eval.external:replay_policy",
                        kwargs={"demo_files": [str(demo)], "embeddings": str(tmp_path / "emb.npz")}, name="replay",
                        episode_files=episode_files, out_path=str(tmp_path / "r.parquet"), n_envs=3, horizon=200)
    direct = evaluate(NearestDemoReplay(load_demo_bank([str(demo)]), eps, emb), eps,
                      RolloutConfig(n_envs=3, horizon=200))
    rec = read_records(tmp_path / "r.parquet")
    assert rec.success.tolist() == [r["success"] for r in direct]
    assert rec.steps.tolist() == [r["steps"] for r in direct]


@pytest.mark.parametrize("spec, match", [("no_colon", "must be 'package.module:factory'"),
                                         ("ectlab.nope:f", "cannot import 'ectlab.nope'"),
                                         ("ectlab.eval.external:nothing", "has no attribute 'nothing'"),
                                         ("ectlab.eval.external:PolicySpecError", "returned PolicySpecError")])
def test_bad_policy_specs_are_named(spec, match):
    with pytest.raises(X.PolicySpecError, match=match):
        X.make_policy(spec, {} if "PolicySpecError" not in spec else {})
