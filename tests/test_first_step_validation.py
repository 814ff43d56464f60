"""First-step diagnostics of the offline validation: branch accuracy at t = 0 with its
Wilson interval, and the noise-decided share (every held-out scene decoded at t = 0 from
16 noise draws), on toy policies of known behaviour."""
from __future__ import annotations

import json

import h5py
import numpy as np
import pandas as pd
import pytest
import torch

from ectlab.stats import wilson
from ectlab.training.synthetic import write_mirrored_counterparts, write_synthetic_demos
from ectlab.training.validation import (N_NOISE_DRAWS, build_validation_set, noise_decided_t0, scene_noise,
                                        validate)

torch.set_num_threads(1)
INSTR = ["put the red block on the plate", "open the top drawer"]


def _double_mirror(src, dst):
    """Counterparts of ``src`` mirrored in x and y (images flipped both ways, x and y
    actions negated): a third branch, so that every family has k = 3 members."""
    rows = write_mirrored_counterparts(src, dst)
    with h5py.File(dst, "r+") as f:
        for g in f["data"].values():
            acts, ee = g["actions"][()], g["obs/ee_pos"][()]
            acts[:, 0] *= -1
            ee[:, 0] *= -1
            g["actions"][...] = acts
            g["obs/ee_pos"][...] = ee
            g["obs/agentview_rgb"][...] = g["obs/agentview_rgb"][()][:, ::-1].copy()
    return rows.assign(transform="mirror_xy")


@pytest.fixture(scope="module")
def vs(tmp_path_factory):
    d = tmp_path_factory.mktemp("firststep")
    a = write_synthetic_demos(d / "task_a.hdf5", 4, 12, 32, task="task_a", instruction=INSTR[0], seed=1)
    b = write_synthetic_demos(d / "task_b.hdf5", 4, 10, 32, task="task_b", instruction=INSTR[1], seed=2)
    pairs = [write_mirrored_counterparts(a, d / "task_a_cp.hdf5"), write_mirrored_counterparts(b, d / "task_b_cp.hdf5"),
             _double_mirror(a, d / "task_a_cp2.hdf5"), _double_mirror(b, d / "task_b_cp2.hdf5")]
    pd.concat(pairs).to_csv(d / "pairs.csv", index=False)
    rng = np.random.default_rng(0)
    emb = {s: rng.normal(size=384).astype(np.float32) for s in INSTR}
    out = build_validation_set([str(a), str(b)], [["demo_0", "demo_1"], ["demo_2"]], str(d / "pairs.csv"), emb,
                               horizon=4)
    assert [f.transforms for f in out.families] == [["original", "mirror_x", "mirror_xy"]] * 3
    return out


class _ToyPolicy:
    """Decodes a recorded chunk of the example's family at the example's t.  The member
    is chosen by ``rule``: ``view`` the member whose agent view the batch shows (reads the
    image), ``noise`` the member picked by the first noise entry (ignores the observation:
    the noise decides), ``fixed`` always the original (one branch whatever the scene)."""

    def __init__(self, vs, rule):
        self.ds, self.rule = vs.dataset, rule
        self.cfg = type("C", (), {"horizon": self.ds.horizon, "action_dim": 7})()
        self.device = torch.device("cpu")
        self.where = {}                                    # agent-view bytes -> (family, member, t)
        for fi, fam in enumerate(vs.families):
            for j, m in enumerate(fam.members):
                for t in range(self.ds.demo_length[m]):
                    self.where[self._key(self.ds.agentview[self.ds.example_index(m, t)])] = (fi, j, t)
        self.families = vs.families

    @staticmethod
    def _key(img):
        return img.numpy().tobytes()

    def _chunk(self, fi, j, t):
        m = self.families[fi].members[j]
        row = self.ds.example_index(m, min(t, self.ds.demo_length[m] - 1))
        return self.ds.actions[self.ds.chunk_index[row]]

    def sample_actions(self, batch, noise=None):
        out = []
        for i, img in enumerate(batch["agentview_rgb"]):
            fi, j, t = self.where[self._key(img)]
            k = len(self.families[fi].members)
            if self.rule == "noise":
                j = min(int(k * float(torch.special.ndtr(noise[i, 0, 0]))), k - 1)
            elif self.rule == "fixed":
                j = 0
            out.append(self._chunk(fi, j, t))
        return torch.stack(out)

    def loss(self, batch, generator=None):
        return torch.zeros(batch["actions"].shape[0])


def test_view_reading_policy_is_right_at_the_first_step(vs):
    v = validate(_ToyPolicy(vs, "view"), vs)
    assert v["branch_acc"] == 1.0 and v["branch_acc_t0"] == 1.0
    assert v["n_branch_decodes_t0"] == 9 and v["branch_acc_t0_by_transform"] == {
        "mirror_x": 1.0, "mirror_xy": 1.0, "original": 1.0}
    assert v["branch_acc_t0_ci"] == pytest.approx(list(wilson(9, 9)[1:]))
    assert v["n_t0_scenes"] == 9
    assert v["t0_own_share"] == 1.0 and v["t0_confident_right"] == 1.0
    assert v["t0_split_share"] == 0.0 and v["t0_confident_wrong"] == 0.0
    json.dumps(v)                                          # validation.json stays writable


def test_noise_driven_policy_splits_and_is_near_chance(vs):
    pol = _ToyPolicy(vs, "noise")
    v = validate(pol, vs)
    assert v["t0_split_share"] == 1.0                      # 16 draws of 3 equiprobable branches
    assert v["t0_confident_right"] == v["t0_confident_wrong"] == 0.0
    assert abs(v["t0_own_share"] - 1 / 3) < 0.12
    # the draws are the scene's own, whatever the batching, and differ between scenes and seeds
    fams = vs.families
    assert noise_decided_t0(pol, vs.dataset, fams, seed=0, max_batch=16) == \
        noise_decided_t0(pol, vs.dataset, fams, seed=0, max_batch=1000)
    assert validate(pol, vs) == v
    n0 = scene_noise(0, 0, N_NOISE_DRAWS, 4, 7)
    assert n0.shape == (16, 4, 7) and torch.equal(n0, scene_noise(0, 0, 16, 4, 7))
    assert not torch.equal(n0, scene_noise(0, 1, 16, 4, 7)) and not torch.equal(n0, scene_noise(1, 0, 16, 4, 7))
    assert noise_decided_t0(pol, vs.dataset, fams, seed=1)["t0_own_share"] != v["t0_own_share"]
    # every scene (demo index m) is decoded from exactly scene_noise(seed, m)
    seen = {}
    decode = pol.sample_actions

    def recording(batch, noise=None):
        for img, z in zip(batch["agentview_rgb"], noise):
            fi, j, _ = pol.where[pol._key(img)]
            seen.setdefault(fams[fi].members[j], []).append(z)
        return decode(batch, noise=noise)

    pol.sample_actions = recording
    noise_decided_t0(pol, vs.dataset, fams, seed=3, max_batch=40)
    assert sorted(seen) == sorted(m for f in fams for m in f.members)
    for m, zs in seen.items():
        assert torch.equal(torch.stack(zs), scene_noise(3, m, N_NOISE_DRAWS, 4, 7))


def test_one_branch_policy_is_confidently_wrong_on_the_counterparts(vs):
    v = validate(_ToyPolicy(vs, "fixed"), vs)
    assert v["t0_split_share"] == 0.0 and v["t0_own_share"] == pytest.approx(1 / 3)
    assert v["t0_confident_right"] == pytest.approx(1 / 3) and v["t0_confident_wrong"] == pytest.approx(2 / 3)
    assert v["branch_acc_t0"] == pytest.approx(1 / 3)
    assert v["branch_acc_t0_by_transform"] == {"mirror_x": 0.0, "mirror_xy": 0.0, "original": 1.0}
    lo, hi = v["branch_acc_t0_ci"]
    assert (lo, hi) == pytest.approx(wilson(3, 9)[1:]) and lo < 1 / 3 < hi
    # t = 0 is measured even when the grid's probe times skip it
    assert validate(_ToyPolicy(vs, "fixed"), vs, probe_times=(8,))["branch_acc_t0"] == pytest.approx(1 / 3)


def test_validation_table_shows_first_step_columns(tmp_path):
    from ectlab.training.validation import validation_figure, validation_table
    paths = []
    for method, row in (("standard", {}), ("ect_data", {"branch_acc_t0": 0.4, "branch_acc_t0_ci": [0.3, 0.5],
                                                        "t0_own_share": 0.45, "t0_split_share": 0.6,
                                                        "t0_confident_wrong": 0.1, "t0_confident_right": 0.3})):
        p = tmp_path / "models" / "prefix" / method / "s100" / "seed0" / "validation.json"
        p.parent.mkdir(parents=True)
        p.write_text(json.dumps([{"step": 10, "branch_acc": 0.5, **row}, {"step": 20, "branch_acc": 0.6, **row}]))
        paths.append(str(p))
    df = validation_table(paths)
    new = ["branch_acc_t0", "branch_acc_t0_lo", "branch_acc_t0_hi", "t0_own_share", "t0_split_share",
           "t0_confident_wrong"]
    assert df.loc[1, new].tolist() == [0.4, 0.3, 0.5, 0.45, 0.6, 0.1]
    assert df.loc[0, new].isna().all()                    # a file from before the first-step metrics
    validation_figure(paths, str(tmp_path / "v.png"))
    assert (tmp_path / "v.png").stat().st_size > 1000


@pytest.mark.parametrize("arch", ["prefix", "cross"])
def test_each_scene_encoded_once_decodes_as_the_repeated_batch(vs, arch, monkeypatch):
    import ectlab.training.validation as val
    from ectlab.policy import PolicyConfig, make_policy
    from ectlab.training import debug_config
    torch.manual_seed(0)
    pol = make_policy(PolicyConfig.from_dict({**debug_config().policy.to_dict(), "arch": arch})).eval()
    calls = []

    class Plain:                                            # the same policy without ``encode``
        cfg, device = pol.cfg, pol.device

        def sample_actions(self, batch, noise=None):
            calls.append(len(noise))
            return pol.sample_actions(batch, noise=noise)

    decoded = []
    translation = val._translation

    def recording(chunks):
        if len(chunks) % N_NOISE_DRAWS == 0:               # decodes, not the families' recorded chunks
            decoded.append(chunks.detach().clone())
        return translation(chunks)

    monkeypatch.setattr(val, "_translation", recording)
    fams = vs.families
    got = noise_decided_t0(pol, vs.dataset, fams, seed=0, max_batch=64)       # 4 scenes per call
    once = torch.cat(decoded)
    decoded.clear()
    assert noise_decided_t0(Plain(), vs.dataset, fams, seed=0) == got and calls == [9 * N_NOISE_DRAWS]
    assert once.shape == (9 * N_NOISE_DRAWS, 4, 7) and once.std() > 0
    torch.testing.assert_close(torch.cat(decoded), once)
    assert got["n_t0_scenes"] == 9 and abs(got["t0_split_share"] + got["t0_confident_right"]
                                           + got["t0_confident_wrong"] - 1) < 1e-12
