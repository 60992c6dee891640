"""Samplers through the bindings: the loop in Rust over Python denoisers."""

import numpy as np
import pytest

from prigo_harness import errors, method

SHAPE = dict(batch=2, horizon=16, action_dim=7)


def smooth(x, t):
    return (0.5 * np.tanh(x) + 0.1 * np.sin(0.01 * t)).astype(x.dtype)


SAMPLERS = {
    "ddpm": lambda: method.Sampler.ddpm(),
    "ddim": lambda: method.Sampler.ddim(),
    "flow0": lambda: method.Sampler.flow_euler(steps=10),
    "flow1": lambda: method.Sampler.flow_euler(steps=10, convention="noise_at_one"),
}


def guidance(eta, **kw):
    return method.Guidance(eta=eta, temperature=0.5, **kw)


def target(rng, c=8):
    return rng.dirichlet(np.ones(c), size=(2, 16))


@pytest.mark.parametrize("name", SAMPLERS)
def test_eta_zero_is_bit_identical(name):
    s = SAMPLERS[name]()
    t = target(np.random.default_rng(0))
    plain = s.sample(smooth, **SHAPE, seed=3)
    zero = s.sample(smooth, **SHAPE, seed=3, guidance=guidance(0.0), target=t, prev_width=0.5)
    np.testing.assert_array_equal(plain.sample, zero.sample)
    assert zero.stats["loss_before"].shape == (s.n_steps, 2)
    assert plain.stats == {}


@pytest.mark.parametrize("name", SAMPLERS)
def test_guidance_lowers_the_loss(name):
    s = SAMPLERS[name]()
    rng = np.random.default_rng(1)
    for seed in range(3):
        t = target(rng)
        out = s.sample(smooth, **SHAPE, seed=seed, guidance=guidance(1e-3), target=t, prev_width=0.5)
        assert (out.stats["loss_after"] < out.stats["loss_before"]).all()
        plain = s.sample(smooth, **SHAPE, seed=seed)
        strong = s.sample(smooth, **SHAPE, seed=seed, guidance=guidance(0.05), target=t, prev_width=0.5)
        lp = method.guidance_loss_grad(plain.sample, t, prev_width=0.5, temperature=0.5)[0].sum()
        lg = method.guidance_loss_grad(strong.sample, t, prev_width=0.5, temperature=0.5)[0].sum()
        assert lg < lp


def test_seeds_explicit_noise_and_dtypes():
    s = method.Sampler.ddpm()
    a = s.sample(smooth, **SHAPE, seed=5)
    b = s.sample(smooth, **SHAPE, seed=5)
    c = s.sample(smooth, **SHAPE, seed=6)
    np.testing.assert_array_equal(a.sample, b.sample)
    assert not np.array_equal(a.sample, c.sample)
    assert a.sample.dtype == np.float32
    noise = np.random.default_rng(0).normal(size=(2, 16, 7))
    seen = []

    def record(x, t):
        seen.append(x.dtype)
        return x  # returning its own input must be safe (no borrow is held)

    f = method.Sampler.flow_euler(steps=4)
    f.sample(record, **SHAPE, noise=noise, float32=False)
    assert seen == [np.float64] * 4
    d1 = method.Sampler.ddim().sample(smooth, **SHAPE, noise=noise, seed=1)
    d2 = method.Sampler.ddim().sample(smooth, **SHAPE, noise=noise, seed=2)
    np.testing.assert_array_equal(d1.sample, d2.sample)  # DDIM is deterministic given the noise


def test_flow_is_exact_on_an_oracle_velocity():
    rng = np.random.default_rng(2)
    goal = rng.normal(size=(2, 16, 7))
    f = method.Sampler.flow_euler(steps=8)
    out = f.sample(lambda x, t: (goal - x) / (1.0 - t), **SHAPE, float32=False)
    np.testing.assert_allclose(out.sample, goal, atol=1e-9)
    g = method.Sampler.flow_euler(steps=8, convention="noise_at_one")
    out = g.sample(lambda x, t: (x - goal) / t, **SHAPE, float32=False)
    np.testing.assert_allclose(out.sample, goal, atol=1e-9)
    assert g.times[0] == 1.0 and f.times[0] == 0.0


def test_denoiser_failures_are_typed_and_name_the_step():
    s = method.Sampler.ddim()
    calls = []

    def nan_later(x, t):
        calls.append(t)
        return x * np.nan if len(calls) == 3 else x

    with pytest.raises(errors.NonFiniteError, match="step 2"):
        s.sample(nan_later, **SHAPE)
    with pytest.raises(errors.ShapeError, match="step 0"):
        s.sample(lambda x, t: x[:, :8], **SHAPE)

    def raises(x, t):
        raise ValueError("network exploded")

    with pytest.raises(errors.DenoiserError, match="network exploded") as info:
        s.sample(raises, **SHAPE)
    assert isinstance(info.value.__cause__, ValueError)
    with pytest.raises(errors.DenoiserError, match="numpy array"):
        s.sample(lambda x, t: [1, 2, 3], **SHAPE)


def test_bad_sampler_and_guidance_options():
    with pytest.raises(errors.ConfigError, match="squaredcos_cap_v2"):
        method.Sampler.ddpm(beta_schedule="cosine")
    with pytest.raises(errors.ConfigError, match="num_inference_steps"):
        method.Sampler.ddim(num_inference_steps=0)
    with pytest.raises(errors.ConfigError, match="noise_at_zero"):
        method.Sampler.flow_euler(convention="rectified")
    with pytest.raises(errors.ConfigError, match="epsilon"):
        method.Sampler.ddpm(prediction_type="v_prediction")
    with pytest.raises(errors.ConfigError, match="eta"):
        method.Guidance(eta=-0.1)
    with pytest.raises(errors.ConfigError, match="window"):
        method.Guidance(window=(0.8, 0.2))
    with pytest.raises(errors.ConfigError, match="noise_level"):
        method.Guidance(eta_schedule="cosine")
    with pytest.raises(errors.ShapeError):
        method.Guidance(scale=[1.0] * 6)
    s = method.Sampler.flow_euler()
    with pytest.raises(errors.ConfigError, match="target"):
        s.sample(smooth, **SHAPE, guidance=guidance(0.1), prev_width=0.5)
    with pytest.raises(errors.ShapeError, match="noise"):
        s.sample(smooth, **SHAPE, noise=np.zeros((1, 16, 7)))
    with pytest.raises(errors.NonFiniteError, match="noise"):
        s.sample(smooth, **SHAPE, noise=np.full((2, 16, 7), np.nan))
    with pytest.raises(errors.ShapeError, match="target"):
        s.sample(smooth, **SHAPE, guidance=guidance(0.1), target=np.ones((2, 16, 6)) / 6, prev_width=0.5)


def test_knobs_window_mask_normalizer():
    rng = np.random.default_rng(7)
    t = target(rng)
    s = method.Sampler.flow_euler(steps=10)
    g = guidance(0.5, window=(0.5, 1.0), eta_schedule="noise_level", dim_mask=[True] * 6 + [False])
    out = s.sample(smooth, **SHAPE, seed=0, guidance=g, target=t, prev_width=0.5)
    assert out.stats["step"] == [5, 6, 7, 8, 9]
    np.testing.assert_allclose(out.stats["eta"], 0.5 * (1 - np.arange(5, 10) / 10))
    plain = s.sample(smooth, **SHAPE, seed=0)
    # The masked gripper dimension is untouched by guidance.
    np.testing.assert_array_equal(out.sample[..., 6], plain.sample[..., 6])
    assert not np.array_equal(out.sample[..., :6], plain.sample[..., :6])
    # A normalizer with scale 2: gradients in normalized units are twice the physical ones.
    g2 = guidance(0.0, scale=[2.0] * 7, offset=[0.0] * 7)
    g1 = guidance(0.0)
    a = s.sample(smooth, **SHAPE, seed=0, guidance=g2, target=t, prev_width=0.5).stats
    b = s.sample(smooth, **SHAPE, seed=0, guidance=g1, target=t, prev_width=0.5).stats
    assert not np.allclose(a["grad_norm"], b["grad_norm"])
    assert g1.with_eta(0.3).eta == 0.3 and g1.eta == 0.0
