"""The replay reference: nearest demonstrated instruction, nearest initial layout,
open-loop replay that ignores observations and succeeds in distribution."""
import numpy as np
import pytest

from ectlab.data.demos import generate_demos
from ectlab.eval.cells import make_episodes
from ectlab.eval.replay import BankDemo, NearestDemoReplay, layout_distance, load_demo_bank, scene_layout
from ectlab.eval.rollout import RolloutConfig, evaluate


def _emb(texts):
    rng = np.random.default_rng(0)
    return {t: rng.normal(size=384).astype(np.float32) for t in texts}


class _Ep:
    def __init__(self, key, instruction, layout):
        import json
        self.key, self.instruction = key, instruction
        self.scene_json = json.dumps({"fixtures": [], "objects": [{"name": n, "pos": p} for n, p in layout.items()]})


def test_layout_distance_and_choice():
    assert layout_distance({"a": [0, 0, 0], "b": [1, 1, 0]}, {"a": [0.3, 0.4, 1], "c": [5, 5, 0]}) == pytest.approx(0.5)
    assert layout_distance({"a": [0, 0]}, {"b": [0, 0]}) == np.inf
    bank = [BankDemo("t0", "put the bowl on the plate", {"bowl": [0.1, 0.0]}, np.full((5, 7), 0.1)),
            BankDemo("t0", "put the bowl on the plate", {"bowl": [0.3, 0.0]}, np.full((5, 7), 0.3)),
            BankDemo("t1", "open the drawer", {"bowl": [0.31, 0.0]}, np.full((5, 7), 0.9))]
    emb = _emb(["put the bowl on the plate", "open the drawer"])
    emb["put the bowl onto the plate"] = emb["put the bowl on the plate"] + 0.01   # a near paraphrase
    eps = [_Ep("e0", "put the bowl onto the plate", {"bowl": [0.29, 0.0]}),
           _Ep("e1", "open the drawer", {"bowl": [0.1, 0.0]})]
    pol = NearestDemoReplay(bank, eps, emb, horizon=4, n_exec=2)
    assert pol.choice == {"e0": 1, "e1": 2}           # instruction first, then layout
    out = pol.act({}, ["x", "x"], keys=[("e0", 0), ("e0", 2)])
    assert out.shape == (2, 4, 7) and np.all(out[0] == 0.3)
    # chunk 2 starts at t = 4: one recorded step, then hold (no motion, last gripper command)
    assert np.all(out[1, 0] == 0.3) and np.all(out[1, 1:, :6] == 0) and np.all(out[1, 1:, 6] == 0.3)
    with pytest.raises(KeyError, match="no embedding"):
        NearestDemoReplay(bank, [_Ep("e2", "unseen text", {})], emb)


def test_replay_of_nearest_demo_succeeds_in_distribution(tmp_path):
    path = tmp_path / "spatial_00.hdf5"
    generate_demos(str(path), "spatial", "spatial_00", 3, 9, seed=11, layout_noise=0.02, waypoint_noise=0.005,
                   image_size=32, control_hz=20, physics_dt=0.002)
    bank = load_demo_bank([str(path)])
    assert len(bank) == 3 and bank[0].task == "spatial_00"
    eps = make_episodes("spatial", "spatial_00", "id", 3, 0, image_size=32)
    pol = NearestDemoReplay(bank, eps, _emb([eps[0].instruction]), n_exec=8)
    for e in eps:   # the chosen demo is the nearest by layout
        lay = scene_layout(e.scene_json)
        assert layout_distance(lay, bank[pol.choice[e.key]].layout) == min(layout_distance(lay, d.layout) for d in bank)
    recs = evaluate(pol, eps, RolloutConfig(n_envs=3, n_exec=8, horizon=260),
                    model_info={"arch": "replay", "method": "replay", "scale": 100, "seed": 0})
    assert sum(r["success"] for r in recs) >= 2
