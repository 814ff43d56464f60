"""Stored reference values of the numerical core (lerobot-style regression pins).

Every number below was computed once from the code of commit 5e7c102 on CPU with one torch
thread, on Linux x86_64 (AMD EPYC), Python 3.11, torch 2.13.0+cpu, numpy 2.4.6, MuJoCo 4.1.0
(offscreen EGL rendering, no GPU), sentence-transformers 6.3.0 / transformers 5.27.1.  They
pin, in this order: policy initialisation, the flow-matching forward pass and losses (and the
first two training updates), one rendered frame, one MiniLM instruction vector, and the
bootstrap / Wilson intervals of the tables.

The run-twice determinism tests elsewhere pass whatever these values are; these fail when
the values themselves move.  Each of them feeds every number of the paper, so a failure means
one of two things:

* an unintended change (initialisation order, a layer, the loss, the time sampler, the
  renderer's camera or materials, the embedding model, the bootstrap's draws): find and undo
  it; or
* a deliberate one: regenerate with ``python tests/test_golden_values.py`` (prints every
  value below from the current code), paste the new literals, and say in the same commit
  which change moved them and why.  A new platform (another torch, numpy, MuJoCo or GL) may
  also move the float values slightly; say so when updating.
"""
from __future__ import annotations

import hashlib
import os
from dataclasses import replace

import numpy as np
import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

import torch  # noqa: E402

RTOL = 1e-5
#: the default training recipe's policy (config/config.yaml ``training.recipe.policy`` on top of the
#: grid's arch / image_size / horizon); pinned here, so that a change of the recipe in the config
#: is seen as one (test_recipe_matches_config) instead of silently moving the pins
RECIPE_POLICY = {"image_size": 64, "horizon": 16, "proprio_features": ["gripper_qpos"], "aux_head": "grasp_place"}
INSTRUCTION = "pick up the black bowl next to the plate and place it on the plate"   # spatial/spatial_00


@pytest.fixture(autouse=True)
def one_thread():
    """Every value is pinned at one torch thread (reductions may round differently with more)."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


# ----------------------------------------------------------------------------- computations
def debug_policy_config(arch: str):
    from ectlab.training import debug_config
    return replace(debug_config().policy, arch=arch)


def recipe_policy_config(arch: str):
    from ectlab.policy import PolicyConfig
    return PolicyConfig.from_dict({"arch": arch, **RECIPE_POLICY})


def build(cfg):
    from ectlab.policy import make_policy
    torch.manual_seed(0)
    return make_policy(cfg)


def param_stats(model) -> tuple[int, float, float]:
    """(parameter count, sum, sum of squares) over all parameters (in float64)."""
    ps = [p.detach().double() for p in model.parameters()]
    return model.num_parameters(), float(sum(p.sum() for p in ps)), float(sum((p * p).sum() for p in ps))


def synthetic_batch(cfg, b: int = 4, seed: int = 0) -> dict:
    """A fixed batch from a seeded torch generator (the layout of tests/test_policy.py)."""
    g = torch.Generator().manual_seed(seed)
    s = cfg.image_size
    out = {
        "agentview_rgb": torch.randint(0, 256, (b, s, s, 3), generator=g, dtype=torch.uint8),
        "eye_in_hand_rgb": torch.randint(0, 256, (b, s, s, 3), generator=g, dtype=torch.uint8),
        "proprio": torch.randn(b, 14, generator=g),
        "lang_emb": torch.nn.functional.normalize(torch.randn(b, 384, generator=g), dim=-1),
        "actions": torch.rand(b, cfg.horizon, cfg.action_dim, generator=g) * 2 - 1,
        "action_mask": torch.ones(b, cfg.horizon, dtype=torch.bool),
    }
    if cfg.aux_dim:
        out["aux_target"] = torch.randn(b, cfg.aux_dim, generator=g)
    return out


def forward_values(arch: str) -> dict:
    """The debug policy of ``arch`` on :func:`synthetic_batch`: the standard and the ECT pair
    loss (noise and time from a generator seeded 1) and the normalised actions decoded from
    fixed noise (generator seeded 2)."""
    from ectlab.training import ect_pair_loss, standard_loss
    cfg = debug_policy_config(arch)
    model = build(cfg)
    batch = synthetic_batch(cfg)
    std = standard_loss(model, batch, torch.Generator().manual_seed(1))
    ect = ect_pair_loss(model, batch, torch.Generator().manual_seed(1))
    model.eval()
    noise = torch.randn(4, cfg.horizon, cfg.action_dim, generator=torch.Generator().manual_seed(2))
    act = model.sample_actions(batch, noise=noise, normalized=True)
    return {"standard": std.loss.item(), "standard_per_example": std.per_example.tolist(),
            "ect": ect.loss.item(), "ect_per_example": ect.per_example.tolist(),
            "action_0_0": act[0, 0].tolist(), "action_3_last": act[3, -1].tolist()}


def recipe_loss_values() -> dict:
    """The default recipe's prefix policy (64 px, gripper opening only, grasp/place auxiliary
    head) on :func:`synthetic_batch`: standard loss with the recipe's aux weight 0.25."""
    from ectlab.training import standard_loss
    cfg = recipe_policy_config("prefix")
    model = build(cfg)
    res = standard_loss(model, synthetic_batch(cfg), torch.Generator().manual_seed(1), aux_weight=0.25)
    return {"loss": res.loss.item(), "per_example": res.per_example.tolist(), "aux": res.aux.item()}


def update_values(arch: str) -> dict:
    """Two training updates of ``debug_config()`` with ``arch`` (AdamW, warm-up, clipping, EMA
    through ``train_step``) on one synthetic batch of its batch size: the logged values, the
    parameters' and the EMA weights' sum and sum of squares, and the first action the updated
    model decodes (normalised) from fixed noise (at initialisation the cross policy's adaLN-zero
    time conditioning makes its decoder blind to the flow time; after an update it is not)."""
    from ectlab.training import EMA, debug_config, train_step
    from ectlab.training.train import make_loss_fn, make_optimizer, make_scheduler
    tc = debug_config(policy={"arch": arch})
    model = build(tc.policy)
    opt = make_optimizer(model, tc)
    sched = make_scheduler(opt, tc)
    ema = EMA(model, tc.ema_decay)
    batch = synthetic_batch(tc.policy, b=tc.batch_size)
    g = torch.Generator().manual_seed(1)
    logs = [train_step(model, opt, sched, ema, batch, make_loss_fn(tc), g, tc.grad_clip, step) for step in range(2)]
    shadow = [v.double() for k, v in ema.state_dict().items() if k in ema.param_names]
    model.eval()
    noise = torch.randn(1, tc.policy.horizon, tc.policy.action_dim, generator=torch.Generator().manual_seed(2))
    act = model.sample_actions({k: v[:1] for k, v in batch.items()}, noise=noise, normalized=True)
    return {"logs": [(r["loss"], r["lr"], r["grad_norm"]) for r in logs], "params": param_stats(model)[1:],
            "ema": (float(sum(v.sum() for v in shadow)), float(sum((v * v).sum() for v in shadow))),
            "action_0_0": act[0, 0].tolist()}


CROP = (slice(32, 40), slice(40, 48))      # 8 x 8 px over the plate, the frame's most textured block


def frame_values() -> dict:
    """spatial/spatial_00's id env reset at seed 0, 64 px: agent-view mean, crop checksums."""
    import gymnasium as gym

    import ectlab.envs as E
    env = gym.make(E.env_id("spatial_00"), image_size=64)
    try:
        obs, info = env.reset(seed=0)
    finally:
        env.close()
    im = obs["agentview_rgb"]
    crop = np.ascontiguousarray(im[CROP])
    return {"shape": im.shape, "episode": info["episode"], "sum": int(im.astype(np.int64).sum()),
            "mean": float(im.astype(np.float64).mean()),
            "crop_sum": int(crop.astype(np.int64).sum()), "crop_sha256": hashlib.sha256(crop.tobytes()).hexdigest(),
            "wrist_mean": float(obs["eye_in_hand_rgb"].astype(np.float64).mean())}


def embedding_values() -> dict:
    os.environ["HF_HUB_OFFLINE"] = "1"
    from ectlab.language.embeddings import embed_texts
    e = embed_texts([INSTRUCTION])[0]
    return {"first5": e[:5].tolist(), "argmax_abs": int(np.abs(e).argmax()), "sum": float(e.astype(np.float64).sum())}


def bootstrap_records(kn):
    import pandas as pd
    return pd.DataFrame([{"seed": s, "episode": i, "success": int(i < k)} for s, (k, n) in enumerate(kn)
                         for i in range(n)])


#: three seeds per method with unequal rollout counts, so the percentiles fall off any coarse grid
BOOT_A = [(7, 10), (5, 7), (10, 12)]
BOOT_B = [(3, 10), (6, 9), (2, 11)]


def bootstrap_values(seed: int = 0, B: int = 2000, alpha: float = 0.05) -> dict:
    from ectlab.stats import hierarchical_bootstrap_diff
    return hierarchical_bootstrap_diff(bootstrap_records(BOOT_A), bootstrap_records(BOOT_B), B=B, seed=seed, alpha=alpha)


# ----------------------------------------------------------------------------- (a) initialisation
@pytest.mark.parametrize("kind, arch, n, total, squares", [
    ("debug", "prefix", 29519, 170.86314846431242, 326.7983712613403),
    ("debug", "cross", 47471, 160.17440670411588, 426.52371988859926),
    ("recipe", "prefix", 584237, 1167.3257712803675, 2499.625762067442),
    ("recipe", "cross", 1029805, 1016.9837270233688, 2934.462235964964),
])
def test_policy_initialisation(kind, arch, n, total, squares):
    """``make_policy`` after ``torch.manual_seed(0)``, for ``debug_config().policy`` and the
    default recipe's policy, both architectures.  A failure: the parameter set, their
    creation order or an initialiser changed, so every trained model (and every number
    of the paper) changes.  Deliberate: regenerate (module docstring)."""
    cfg = debug_policy_config(arch) if kind == "debug" else recipe_policy_config(arch)
    got_n, got_total, got_squares = param_stats(build(cfg))
    assert got_n == n
    # float64 sums of the same float32 values agree to ~1e-15 whatever the summation order;
    # 1e-9 still sees one parameter of ~30k moved by 1e-4 (rtol 1e-5 would not)
    assert (got_total, got_squares) == pytest.approx((total, squares), rel=1e-9)


def test_recipe_matches_config():
    """:data:`RECIPE_POLICY` is config/config.yaml's training recipe.  A failure: the recipe
    changed in the config; update :data:`RECIPE_POLICY` and regenerate the recipe pins."""
    from pathlib import Path

    from ectlab.config import load_config
    cfg = load_config(Path(__file__).resolve().parents[1] / "config" / "config.yaml")
    tr = cfg["training"]
    grid = {"image_size": cfg["sim"]["image_size"], "horizon": tr["horizon"]}
    assert {**grid, **tr["recipe"]["policy"]} == RECIPE_POLICY


# ----------------------------------------------------------------------------- (b) forward and loss
FORWARD = {
    "prefix": {
        "standard": 1.4565798044204712,
        "standard_per_example": [1.2238810062408447, 1.7220607995986938, 1.4842411279678345, 1.3961362838745117],
        "ect": 2.8005595207214355,
        "ect_per_example": [1.3050439357757568, 1.6101950407028198, 1.280748724937439, 1.405131220817566],
    },
    "cross": {
        "standard": 1.2416020631790161,
        "standard_per_example": [1.2246845960617065, 1.327357530593872, 1.1736904382705688, 1.240675926208496],
        "ect": 2.041776418685913,
        "ect_per_example": [1.2436802387237549, 0.8559758067131042, 1.2340574264526367, 0.7498393058776855],
    },
}


@pytest.mark.parametrize("arch", ["prefix", "cross"])
def test_forward_and_flow_matching_loss(arch):
    """The debug policy's standard and ECT pair losses, per example, on a fixed synthetic batch
    with fixed noise and flow times, and the actions it decodes from fixed noise.  A failure:
    the forward pass, the flow interpolation / target, the time sampler, the pair sharing of
    noise and time, or the Euler decoder changed; every trained model and every paper number
    moves.  Deliberate: regenerate (module docstring)."""
    got = forward_values(arch)
    want = FORWARD[arch]
    for key in ("standard", "ect"):
        assert got[key] == pytest.approx(want[key], rel=RTOL), key
        np.testing.assert_allclose(got[f"{key}_per_example"], want[f"{key}_per_example"], rtol=RTOL, err_msg=key)
    np.testing.assert_allclose(got["action_0_0"], ACTIONS[arch][0], rtol=RTOL, atol=1e-6)
    np.testing.assert_allclose(got["action_3_last"], ACTIONS[arch][1], rtol=RTOL, atol=1e-6)


#: (first action of example 0, last action of example 3), normalised (before the clamp to the data range)
ACTIONS = {
    "prefix": ([-1.5861157178878784, 1.5650031566619873, -0.9340940117835999, -1.1795735359191895,
                -0.9166349172592163, 0.7196601629257202, -0.9050816893577576],
               [-0.8115487694740295, 0.5604895353317261, -0.6280686259269714, -0.18726007640361786,
                0.12268689274787903, -0.2027442753314972, 1.2861803770065308]),
    "cross": ([-0.8739725351333618, 0.09782639145851135, -1.1349624395370483, -1.2893449068069458,
               -1.1435128450393677, 1.0736643075942993, -0.8610026836395264],
              [-1.1211345195770264, -0.5414313077926636, 0.053463950753211975, 0.07139676809310913,
               -1.0119895935058594, 0.008859314024448395, 0.39833277463912964]),
}


def test_recipe_loss_with_auxiliary_head():
    """The default recipe's prefix policy (64 px, gripper opening, grasp/place auxiliary head)
    on a fixed batch: the standard loss with the recipe's aux weight 0.25, its per-example
    flow losses and the auxiliary loss.  A failure: as for the forward test, or the auxiliary
    readout changed.  Deliberate: regenerate (module docstring)."""
    got = recipe_loss_values()
    assert got["loss"] == pytest.approx(2.1258325576782227, rel=RTOL)
    assert got["aux"] == pytest.approx(0.978101372718811, rel=RTOL)
    np.testing.assert_allclose(got["per_example"], [1.719019889831543, 1.9440490007400513, 2.007127046585083,
                                                    1.8550329208374023], rtol=RTOL)


UPDATES = {
    "prefix": {"logs": [(1.7957372665405273, 0.0005, 5.5089287757873535), (1.4484795331954956, 0.001, 3.976612091064453)],
               "params": (171.1469810965391, 326.8019609349246), "ema": (171.12027386402633, 326.79782914913727),
               "action_0_0": [-1.2177090644836426, 0.48196807503700256, -0.8501939177513123, -0.861352801322937,
                              -1.4297611713409424, 1.1106466054916382, -0.6092620491981506]},
    "cross": {"logs": [(1.5621743202209473, 0.0005, 2.2230708599090576), (1.4080790281295776, 0.001, 2.547694206237793)],
              "params": (159.98871218188629, 426.50120144191965), "ema": (160.0072714619838, 426.49564480795686),
              "action_0_0": [-0.5713683366775513, 0.43908435106277466, -1.2890002727508545, -1.2149302959442139,
                             -1.0820424556732178, 1.1262993812561035, -0.8512267470359802]},
}


@pytest.mark.parametrize("arch", ["prefix", "cross"])
def test_first_two_updates(arch):
    """Two ``train_step`` updates of ``debug_config()`` on one fixed batch: the logged loss,
    learning rate (warm-up) and pre-clipping gradient norm of each, the sums of the parameters
    and of the EMA weights, and the updated model's first decoded action.  A failure: the loss,
    the backward pass, clipping, AdamW (its parameter groups / weight decay), the schedule, the
    EMA or the decoder changed; every trained model moves.  Deliberate: regenerate (module
    docstring)."""
    got, want = update_values(arch), UPDATES[arch]
    for g_row, w_row in zip(got["logs"], want["logs"], strict=True):
        assert g_row == pytest.approx(w_row, rel=RTOL)
    # parameter sums at a tighter tolerance than the forward values: an update of lr 1e-3 moves
    # the sum of ~30k parameters by a few 1e-4 relative, a wrong weight decay by less than 1e-5
    assert got["params"] == pytest.approx(want["params"], rel=1e-7)
    assert got["ema"] == pytest.approx(want["ema"], rel=1e-7)
    np.testing.assert_allclose(got["action_0_0"], want["action_0_0"], rtol=RTOL, atol=1e-6)


# ----------------------------------------------------------------------------- (c) a rendered frame
def test_rendered_frame():
    """One reset of spatial/spatial_00 (id cell) at seed 0, 64 px: the agent view's mean (and its
    exact pixel sum, which a one-pixel change moves), an 8 x 8 crop over the plate (sum and
    sha256) and the wrist view's mean.  A failure: the
    scene (layout sampling, assets, materials, lights), the camera or the renderer changed,
    so every demo and evaluation image changes.  Deliberate: regenerate (module docstring);
    another GL implementation may legitimately differ in a few pixels (say so)."""
    got = frame_values()
    assert got["shape"] == (64, 64, 3)
    assert got["episode"] == 1826701614
    assert got["mean"] == pytest.approx(114.95027669270833, rel=RTOL)
    assert got["sum"] == 1412509
    assert got["wrist_mean"] == pytest.approx(118.02091471354167, rel=RTOL)
    assert got["crop_sum"] == 32703
    assert got["crop_sha256"] == "655dc361df100dce4cba51b61fcdf033af940fd6b111d22be847cc652e26fc59"


# ----------------------------------------------------------------------------- (d) MiniLM
def test_minilm_embedding():
    """all-MiniLM-L6-v2 (bundled, offline) of spatial_00's instruction: its first five values,
    largest entry and sum.  A failure: the model files, tokenizer, pooling or normalisation
    changed, so every instruction embedding (and every trained model) changes.  Deliberate:
    regenerate (module docstring) and rebuild every embeddings file."""
    got = embedding_values()
    np.testing.assert_allclose(got["first5"], [0.027395809069275856, 0.07099401950836182, -0.06464768201112747,
                                               -0.03076046146452427, -0.056236956268548965], rtol=RTOL, atol=1e-7)
    assert got["argmax_abs"] == 178
    assert got["sum"] == pytest.approx(0.19074652951236182, rel=RTOL)


# ----------------------------------------------------------------------------- (e) statistics
@pytest.mark.parametrize("seed, B, alpha, lo, hi", [
    (0, 2000, 0.05, 0.013683261183261037, 0.6725108225108221),
    (1, 2000, 0.05, 0.028834776334776265, 0.6912824675324675),
    (0, 1999, 0.05, 0.03564213564213552, 0.6759307359307358),
    (0, 2000, 0.10, 0.06027898027898027, 0.6312433862433862),
])
def test_hierarchical_bootstrap_interval(seed, B, alpha, lo, hi):
    """The seed-level bootstrap of the tables on a fixed 3-seed x 3-seed dataset with unequal
    rollout counts (point estimate 0.3664).  A failure: the resampling (its levels, the order
    of its draws, the rates' weighting) or the percentile rule changed, so every interval of
    the tables moves.  Deliberate: regenerate (module docstring)."""
    got = bootstrap_values(seed, B, alpha)
    assert got["B"] == B
    assert got["diff"] == pytest.approx(0.3663780663780664, rel=1e-12)
    assert (got["lo"], got["hi"]) == pytest.approx((lo, hi), rel=RTOL)


def test_wilson_7_of_10_textbook():
    """Wilson 95% score interval for 7/10: 0.3968 to 0.8922 (the textbook value, e.g. Newcombe
    1998's method 3 or Agresti & Coull 1998).  A failure: the interval of every success-rate
    cell is wrong; there is no deliberate update."""
    from ectlab.stats import wilson
    p, lo, hi = wilson(7, 10)
    assert p == 0.7
    assert round(lo, 4) == 0.3968 and round(hi, 4) == 0.8922


if __name__ == "__main__":       # regenerate: print every pinned value from the current code
    import pprint
    torch.set_num_threads(1)
    for kind, fn in (("debug", debug_policy_config), ("recipe", recipe_policy_config)):
        for arch in ("prefix", "cross"):
            print("init", kind, arch, param_stats(build(fn(arch))))
    for arch in ("prefix", "cross"):
        print("forward", arch); pprint.pprint(forward_values(arch))
    print("recipe loss"); pprint.pprint(recipe_loss_values())
    for arch in ("prefix", "cross"):
        print("updates", arch); pprint.pprint(update_values(arch))
    print("frame"); pprint.pprint(frame_values())
    print("embedding"); pprint.pprint(embedding_values())
    for args in ((0, 2000, 0.05), (1, 2000, 0.05), (0, 1999, 0.05), (0, 2000, 0.10)):
        print("bootstrap", args, bootstrap_values(*args))
