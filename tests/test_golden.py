"""Golden values: literals computed once with the code of commit 30180c0 (or taken from the
published papers), so an unintended change to seed derivation, the scripted expert, its
noise, or the interval statistics fails here, although every run-twice determinism test
still passes.  A deliberate change updates the literal in the same commit and says why."""
import h5py
import numpy as np
import pytest

from ectlab.seeding import derive_seed
from ectlab.stats import newcombe, wilson


@pytest.mark.parametrize("parts, seed", [
    ((0, "spatial", "spatial_00"), 2055331263),      # the demos job's task seed (demos.smk: task_seed)
    ((0, "noise_time_augment"), 1734780247),         # the trainer's noise / time / augmentation stream
    ((0, "sampler", "standard"), 590694745),         # the trainer's batch sampler
    ((1, "subsets", "goal_01"), 1055725185),         # the data-scale subsets
    ((7, "heldout", "spatial/spatial_00"), 297418118),
])
def test_derived_seeds(parts, seed):
    assert derive_seed(*parts) == seed


def test_first_expert_demo_of_spatial_00(tmp_path):
    """The demos job for spatial/spatial_00 at the master seed 0 with the smoke config's
    demo settings (images at 16 px: the resolution changes no action): its first demo's
    length, first actions, one mid-episode action and final end-effector position."""
    from ectlab.data.demos import generate_demos
    p = tmp_path / "spatial_00.hdf5"
    res = generate_demos(out_path=str(p), suite="spatial", task="spatial_00", n_demos=1, max_attempts=3,
                         seed=derive_seed(0, "spatial", "spatial_00"), layout_noise=0.02, waypoint_noise=0.005,
                         image_size=16, control_hz=20, physics_dt=0.002)
    assert res["attempts"] == 1 and res["successes"] == 1
    with h5py.File(p, "r") as f:
        d = f["data/demo_0"]
        assert int(d.attrs["num_samples"]) == 130
        a = d["actions"][:]
        ee_last = d["obs/ee_pos"][-1]
    np.testing.assert_allclose(a[:3], [
        [-0.2486265, 0.5451551, -0.5300856, -0.0000064468, -0.0000771691, 0.0000244879, -1.0],
        [-0.24824277, 0.54450685, -0.5309311, -0.016424539, -0.033299863, -0.034266017, -1.0],
        [-0.24717852, 0.5434753, -0.5324823, -0.017077787, -0.034716174, -0.03997897, -1.0],
    ], rtol=0, atol=1e-6)
    np.testing.assert_allclose(a[40], [-0.0042915056, -0.0013169361, 0.5999832, -0.0000498265, 0.0011635026,
                                       -0.002017309, 1.0], rtol=0, atol=1e-6)
    np.testing.assert_allclose(ee_last, [0.05297546, 0.17866576, 0.26501754], rtol=0, atol=1e-6)


@pytest.mark.parametrize("k, n, lo, hi", [
    # Newcombe (1998), "Two-sided confidence intervals for the single proportion",
    # Stat. Med. 17:857-872, Table II, method 3 (Wilson score, no continuity correction)
    (81, 263, 0.2553, 0.3662),
    (15, 148, 0.0624, 0.1605),
    (0, 20, 0.0000, 0.1611),
    (1, 29, 0.0061, 0.1718),
])
def test_wilson_against_newcombe_1998(k, n, lo, hi):
    p, got_lo, got_hi = wilson(k, n)
    assert p == k / n
    assert (got_lo, got_hi) == pytest.approx((lo, hi), abs=5e-5)


@pytest.mark.parametrize("k1, n1, k2, n2, lo, hi", [
    # Newcombe (1998), "Interval estimation for the difference between independent
    # proportions", Stat. Med. 17:873-890, Table II, method 10 (hybrid score)
    (56, 70, 48, 80, 0.0524, 0.3339),
    (9, 10, 3, 10, 0.1705, 0.8090),
    (6, 7, 2, 7, 0.0582, 0.8062),
    (5, 56, 0, 29, -0.0381, 0.1926),
    (0, 10, 0, 20, -0.1611, 0.2775),
    (0, 10, 0, 10, -0.2775, 0.2775),
    (10, 10, 0, 20, 0.6791, 1.0000),
    (10, 10, 0, 10, 0.6075, 1.0000),
])
def test_newcombe_against_newcombe_1998(k1, n1, k2, n2, lo, hi):
    d, got_lo, got_hi = newcombe(k1, n1, k2, n2)
    assert d == pytest.approx(k1 / n1 - k2 / n2, abs=1e-12)
    assert (got_lo, got_hi) == pytest.approx((lo, hi), abs=5e-5)
