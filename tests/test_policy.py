"""Flow-matching policies: shapes, flow maths, normalisation, prefix-KV / feature replacement."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from ectlab.policy import CrossPolicy, NormStats, PolicyConfig, PrefixPolicy, make_policy, flow
from ectlab.policy.normalization import Normalizer

torch.set_num_threads(1)

TINY = dict(image_size=32, horizon=4, d_model=32, n_heads=2, n_prefix_layers=2, n_action_layers=2,
            vision_stem=2, vision_channels=(8, 16), vision_groups=4, grid=2, num_inference_steps=3)


def make_batch(cfg: PolicyConfig, b: int = 3, seed: int = 0) -> dict:
    g = torch.Generator().manual_seed(seed)
    s = cfg.image_size
    return {
        "agentview_rgb": torch.randint(0, 256, (b, s, s, 3), generator=g, dtype=torch.uint8),
        "eye_in_hand_rgb": torch.randint(0, 256, (b, s, s, 3), generator=g, dtype=torch.uint8),
        "proprio": torch.randn(b, 14, generator=g),
        "lang_emb": torch.nn.functional.normalize(torch.randn(b, 384, generator=g), dim=-1),
        "actions": torch.rand(b, cfg.horizon, cfg.action_dim, generator=g) * 2 - 1,
        "action_mask": torch.ones(b, cfg.horizon, dtype=torch.bool),
    }


@pytest.fixture(params=["prefix", "cross"])
def tiny(request):
    torch.manual_seed(0)
    cfg = PolicyConfig(arch=request.param, **TINY)
    return make_policy(cfg).eval(), cfg


def test_default_sizes():
    torch.manual_seed(0)
    counts = {a: make_policy(PolicyConfig(arch=a)).num_parameters() for a in ("prefix", "cross")}
    for a, n in counts.items():
        assert 4e5 < n < 1.2e6, (a, n)
    assert isinstance(make_policy(PolicyConfig(arch="prefix")), PrefixPolicy)
    assert isinstance(make_policy(PolicyConfig(arch="cross")), CrossPolicy)


def test_config_validation_and_roundtrip():
    with pytest.raises(ValueError):
        PolicyConfig(arch="transformer")
    with pytest.raises(ValueError):
        PolicyConfig(d_model=30, n_heads=4)
    cfg = PolicyConfig(arch="cross", **TINY)
    assert PolicyConfig.from_dict(cfg.to_dict()) == cfg
    assert cfg.num_prefix_tokens == 2 * 2 * 2 + 2


def test_loss_and_sampling_shapes(tiny):
    policy, cfg = tiny
    batch = make_batch(cfg)
    per = policy.loss(batch, generator=torch.Generator().manual_seed(0))
    assert per.shape == (3,) and torch.isfinite(per).all()
    acts = policy.sample_actions(batch, generator=torch.Generator().manual_seed(1))
    assert acts.shape == (3, cfg.horizon, cfg.action_dim)
    assert acts.min() >= -1 and acts.max() <= 1     # default stats: [-1, 1]
    per.mean().backward()
    assert all(p.grad is not None for p in policy.parameters()), "some parameter gets no gradient"


def test_external_noise_and_time_are_used(tiny):
    policy, cfg = tiny
    batch = make_batch(cfg)
    noise = torch.randn(3, cfg.horizon, cfg.action_dim)
    t = torch.tensor([0.1, 0.5, 0.9])
    l1 = policy.loss(batch, noise=noise, t=t)
    l2 = policy.loss(batch, noise=noise.clone(), t=t.clone())
    assert torch.equal(l1, l2)
    l3 = policy.loss(batch, noise=noise, t=torch.tensor([0.2, 0.5, 0.9]))
    assert l3[0] != l1[0] and torch.equal(l3[1:], l1[1:])
    with pytest.raises(ValueError):
        policy.loss(batch, noise=noise[:, :2], t=t)


def test_loss_matches_definition():
    torch.manual_seed(0)
    cfg = PolicyConfig(arch="prefix", **TINY)
    policy = make_policy(cfg)
    batch = make_batch(cfg)
    noise = torch.randn(3, cfg.horizon, cfg.action_dim)
    t = torch.tensor([0.0, 0.3, 0.7])
    a = policy.normalizer.normalize_actions(batch["actions"])
    a_t = (1 - t[:, None, None]) * noise + t[:, None, None] * a
    v = policy(batch, a_t, t)
    expected = ((v - (a - noise)) ** 2).mean((1, 2))
    torch.testing.assert_close(policy.loss(batch, noise=noise, t=t), expected)


def test_mask_padded_excludes_steps():
    torch.manual_seed(0)
    cfg = PolicyConfig(arch="cross", mask_padded=True, **TINY)
    policy = make_policy(cfg)
    batch = make_batch(cfg)
    noise, t = torch.randn(3, cfg.horizon, cfg.action_dim), torch.full((3,), 0.5)
    batch["action_mask"][:, 2:] = False
    base = policy.loss(batch, noise=noise, t=t)
    batch2 = dict(batch, actions=batch["actions"].clone())
    batch2["actions"][:, 2:] = 0.123                                  # change only padded steps
    assert torch.allclose(base, policy.loss(batch2, noise=noise, t=t))


def test_prefix_kv_replacement_identity():
    torch.manual_seed(0)
    cfg = PolicyConfig(arch="prefix", **TINY)
    policy = make_policy(cfg).eval()
    batch = make_batch(cfg)
    kv = policy.prefix_kv(batch)
    assert len(kv) == cfg.n_prefix_layers
    for k, v in kv:
        assert k.shape == v.shape == (3, cfg.n_heads, cfg.num_prefix_tokens, cfg.d_model // cfg.n_heads)
    a_t = torch.randn(3, cfg.horizon, cfg.action_dim)
    t = torch.tensor([0.2, 0.4, 0.6])
    with torch.no_grad():
        natural = policy(batch, a_t, t)
        replaced = policy(batch, a_t, t, prefix_kv=[(k.clone(), v.clone()) for k, v in kv])
        assert torch.equal(natural, replaced)
        g = lambda: torch.Generator().manual_seed(5)  # noqa: E731
        assert torch.equal(policy.sample_actions(batch, generator=g()),
                           policy.sample_actions(batch, generator=g(), context=kv))
        other = policy.prefix_kv(make_batch(cfg, seed=1))
        patched = policy(batch, a_t, t, prefix_kv=other)
        assert not torch.allclose(natural, patched)
        # the patched output only depends on the cache, not on the batch it is run with
        assert torch.equal(patched, policy(make_batch(cfg, seed=7), a_t, t, prefix_kv=other))


def test_cross_feature_replacement_identity():
    torch.manual_seed(0)
    cfg = PolicyConfig(arch="cross", **TINY)
    policy = make_policy(cfg).eval()
    batch = make_batch(cfg)
    feats = policy.features(batch)
    assert feats.shape == (3, cfg.num_prefix_tokens, cfg.d_model)
    a_t, t = torch.randn(3, cfg.horizon, cfg.action_dim), torch.tensor([0.2, 0.4, 0.6])
    with torch.no_grad():
        assert torch.equal(policy(batch, a_t, t), policy(batch, a_t, t, features=feats.clone()))


def test_time_sampling_distribution():
    g = torch.Generator().manual_seed(0)
    t = flow.sample_time(200_000, 1.5, 0.999, g)
    assert t.min() >= 0 and t.max() <= 0.999
    # t = s (1 - u), u ~ Beta(1.5, 1): E[t] = s * (1 - 1.5 / 2.5) = 0.3996
    assert abs(t.mean().item() - 0.3996) < 0.005
    assert (t < 0.5).float().mean() > 0.6          # noisy times are favoured


def test_euler_integration_exact_for_constant_velocity():
    a0 = torch.randn(2, 4, 7)
    target = torch.randn(2, 4, 7)
    out = flow.euler_integrate(lambda a, t: target - a0, a0, 10)
    torch.testing.assert_close(out, target)


def test_normalizer_roundtrip():
    rng = np.random.default_rng(0)
    acts = rng.uniform(-0.5, 0.8, (100, 7)).astype(np.float32)
    acts[:, 6] = 1.0                                              # constant dimension
    prop = rng.normal(2.0, 3.0, (100, 14)).astype(np.float32)
    stats = NormStats.from_arrays(acts, prop)
    assert NormStats.from_dict(stats.to_dict()) == stats
    n = Normalizer(7, 14)
    n.set_stats(stats)
    a = torch.from_numpy(acts)
    an = n.normalize_actions(a)
    assert an[:, :6].min() >= -1 - 1e-6 and an[:, :6].max() <= 1 + 1e-6
    assert torch.isfinite(an).all() and torch.all(an[:, 6] == 0)
    torch.testing.assert_close(n.unnormalize_actions(an), a)
    pn = n.normalize_proprio(torch.from_numpy(prop))
    torch.testing.assert_close(pn.mean(0), torch.zeros(14), atol=1e-4, rtol=0)
    # buffers are part of the state dict
    m = make_policy(PolicyConfig(arch="prefix", **TINY))
    m.set_norm_stats(stats)
    assert "normalizer.action_min" in m.state_dict()
    m2 = make_policy(PolicyConfig(arch="prefix", **TINY))
    m2.load_state_dict(m.state_dict())
    assert m2.normalizer.get_stats() == m.normalizer.get_stats()


@pytest.mark.parametrize("guidance", [1.0, 1.5])
def test_sampling_cache_is_bit_identical(tiny, guidance):
    """sample_actions reuses per-observation work across the Euler steps (velocity_fn: the
    cross family's per-block cross-attention keys / values); its chunks equal, bit for bit, an
    Euler loop calling the plain velocity() each step."""
    import dataclasses
    policy, cfg = tiny
    if guidance != 1.0:
        policy.cfg = dataclasses.replace(cfg, guidance_weight=guidance)
    batch = make_batch(cfg, b=4)
    noise = torch.randn(4, cfg.horizon, cfg.action_dim, generator=torch.Generator().manual_seed(1))
    with torch.inference_mode():
        got = policy.sample_actions(batch, noise=noise, num_steps=4)
        ctx = policy.encode(batch)
        if guidance != 1.0:
            blank = dict(batch)
            blank["agentview_rgb"] = torch.zeros_like(batch["agentview_rgb"])
            unc = policy.encode(blank)

            def vel(a, t):
                vu = policy.velocity(unc, a, t)
                return vu + guidance * (policy.velocity(ctx, a, t) - vu)
        else:
            def vel(a, t):
                return policy.velocity(ctx, a, t)
        ref = policy.normalizer.unnormalize_actions(flow.euler_integrate(vel, noise, 4))
    policy.cfg = cfg
    assert torch.equal(got, ref)
