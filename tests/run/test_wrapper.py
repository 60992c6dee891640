"""The guidance wrapper on a real suite env with a small Python sampling policy."""

import numpy as np
import pytest

from prigo_harness import envs, errors, method
from prigo_harness.policies.protocols import SamplingPolicyAdapter
from prigo_harness.policies.wrapper import PrimitiveGuidanceWrapper, make_pair

H, A = 16, 7


class TinyFlow:
    """A fixed random-feature flow policy: the velocity pulls the sample towards a
    chunk computed from the end-effector position (no training; enough to move)."""

    kind, horizon, action_dim = "flow", H, A
    normalizer = (np.full(A, 0.5), np.zeros(A))
    schedule = method.Sampler.flow_euler(steps=5)

    def __init__(self):
        rng = np.random.default_rng(0)
        self.w = rng.normal(size=(3, H * A)) * 0.5

    def condition(self, obs, instruction):
        return np.tanh(obs["robot0_eef_pos"] @ self.w).reshape(1, H, A)

    def predict(self, cond, sample, t):
        return ((cond - sample) / (1.0 - t)).astype(np.float32)


class UniformPANet:
    """A predictor without a network: every primitive equally likely."""

    taxonomy = "full"

    def reset(self, obs):
        pass

    def observe(self, obs):
        pass

    def predict(self, obs, instruction):
        return np.full((H, 8), 1 / 8)


def make_env():
    return envs.make("libero_goal", task=0, step_budget=40)


def run_chunks(w, seed, chunks=3):
    """The first ``chunks`` chunks of an episode: executed actions, labels, end positions."""
    obs, info = w.reset(seed=seed, options={"init_state": 1})
    out = []
    for _ in range(chunks):
        obs, r, term, trunc, info = w.step(None)
        out.append((info["executed_actions"].copy(), info["labels"].copy(), obs["robot0_eef_pos"].copy()))
        if term or trunc:
            break
    return out


@pytest.fixture(scope="module")
def pair0():
    return make_pair(make_env, TinyFlow(), UniformPANet(), method.Guidance(eta=0.0, temperature=0.5))


def test_eta_zero_pair_executes_identical_trajectories(pair0):
    guided, plain = pair0
    a, b = run_chunks(guided, 5), run_chunks(plain, 5)
    assert len(a) == 3
    for (xa, la, pa), (xb, lb, pb) in zip(a, b):
        np.testing.assert_array_equal(xa, xb)
        np.testing.assert_array_equal(la, lb)
        np.testing.assert_array_equal(pa, pb)


def test_same_seed_same_episode_and_info_fields(pair0):
    guided, _ = pair0
    assert run_chunks(guided, 9)[0][0].tolist() == run_chunks(guided, 9)[0][0].tolist()
    assert run_chunks(guided, 9)[0][0].tolist() != run_chunks(guided, 10)[0][0].tolist()
    guided.reset(seed=1, options={"init_state": 0})
    _, _, _, _, info = guided.step(None)
    assert info["executed_actions"].shape == (8, 7)
    assert info["labels"].shape == (8,) and info["labels"].dtype == np.int64
    assert set(info["guidance"]) >= {"loss_before", "loss_after", "grad_norm"}
    assert info["panet"].shape == (H, 8) and info["chunk"] == 0 and info["sample_ms"] > 0
    assert "instruction" in info and "is_success" in info


def test_guidance_changes_the_chunk_and_lowers_its_loss():
    guided, plain = make_pair(make_env, TinyFlow(), UniformPANet(), method.Guidance(eta=0.2, temperature=0.5))
    a, b = run_chunks(guided, 3, chunks=1), run_chunks(plain, 3, chunks=1)
    assert not np.array_equal(a[0][0], b[0][0])
    guided.reset(seed=3, options={"init_state": 1})
    _, _, _, _, info = guided.step(None)
    g = info["guidance"]
    assert (g["loss_after"] <= g["loss_before"]).all()


def test_bad_noise_and_config_are_typed():
    w = PrimitiveGuidanceWrapper(make_env(), TinyFlow())
    w.reset(seed=0)
    with pytest.raises(errors.ShapeError):
        w.step(np.zeros((8, 7)))
    bad = np.zeros((H, A))
    bad[2, 3] = np.nan
    with pytest.raises(errors.NonFiniteError):
        w.step(bad)
    with pytest.raises(errors.ConfigError, match="PANet"):
        PrimitiveGuidanceWrapper(make_env(), TinyFlow(), guidance=method.Guidance())
    with pytest.raises(errors.ConfigError, match="n_action_steps"):
        PrimitiveGuidanceWrapper(make_env(), TinyFlow(), n_action_steps=17)
    with pytest.raises(errors.ConfigError, match="taxonomy"):
        PrimitiveGuidanceWrapper(make_env(), TinyFlow(), UniformPANet(), method.Guidance(taxonomy="no_hybrid"))
    with pytest.raises(errors.ConfigError, match="SamplingPolicy"):
        PrimitiveGuidanceWrapper(make_env(), object())
    # An explicit noise chunk is used as given: the same noise gives the same chunk.
    noise = np.random.default_rng(0).normal(size=(H, A)).astype(np.float32)
    w.reset(seed=0, options={"init_state": 2})
    x1 = w.step(noise)[4]["executed_actions"]
    w.reset(seed=0, options={"init_state": 2})
    x2 = w.step(noise)[4]["executed_actions"]
    np.testing.assert_array_equal(x1, x2)
    adapter = SamplingPolicyAdapter(TinyFlow())
    assert (adapter.horizon, adapter.action_dim) == (H, A)
    np.testing.assert_array_equal(adapter.scale, TinyFlow.normalizer[0])
