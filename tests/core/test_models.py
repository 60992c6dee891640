"""Native policies and PANet from Python: tiny models trained for a few steps, sampling
(guided and not), save/load round trips, determinism, typed errors for bad files."""

import json

import numpy as np
import pytest

from prigo_harness.policies.obs import ObsHistory, state_vector
from prigo_harness import _core
from prigo_harness.policies import checkpoints
from prigo_harness.method import Guidance
from prigo_harness.errors import CheckpointError, ConfigError, ShapeError

TINY_POLICY = {"horizon": 8, "n_action_steps": 4, "text_dim": 8,
               "unet": {"down_dims": [16, 32], "time_embed_dim": 16, "n_groups": 4}}
TINY_PANET = {"width": 16, "heads": 2, "queries": 4, "qformer_layers": 1, "head_hidden": 32}
THR = (0.1, 0.15, 0.5)


def synthetic(episodes=6, length=20, obs_dim=6, seed=0):
    rng = np.random.default_rng(seed)
    obs, acts, ends, instr = [], [], [], []
    for e in range(episodes):
        sign = 1.0 if e % 2 == 0 else -1.0
        for k in range(length):
            phase = k / length
            a = np.zeros(7)
            a[0] = 0.5 * sign if phase < 0.6 else 0.0
            a[6] = 1.0 if phase >= 0.6 else -1.0
            acts.append(a)
            obs.append(np.r_[phase, sign, a[6], rng.normal(size=obs_dim - 3) * 0.05])
        ends.append(len(acts))
        instr.append("push the bowl forward" if sign > 0 else "pull the bowl back")
    return np.array(obs), np.array(acts), ends, instr


@pytest.fixture(scope="module")
def data():
    return synthetic()


@pytest.fixture(scope="module")
def fp(data, tmp_path_factory):
    out = tmp_path_factory.mktemp("fp") / "fp"
    return _core.train_policy(*data, kind="flow", out=str(out), config=json.dumps(TINY_POLICY), steps=30,
                              batch_size=16, f16=False, log_every=10), out


def test_training_logs_falling_loss_and_progress(data, tmp_path):
    seen = []
    p = _core.train_policy(*data, kind="diffusion", out=str(tmp_path / "dp"), config=json.dumps(TINY_POLICY), steps=40,
                           batch_size=16, log_every=10, progress=lambda s, l: seen.append((s, l)))
    assert [s for s, _ in seen] == [10, 20, 30, 40]
    losses = [pt["loss"] for pt in checkpoints.meta(p)["training"]["losses"]]
    assert losses[-1] < losses[0]
    assert (tmp_path / "dp.json").is_file() and (tmp_path / "dp.safetensors").is_file()


def test_progress_exception_stops_training(data, tmp_path):
    def stop(step, loss):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        _core.train_policy(*data, kind="flow", out=str(tmp_path / "x"), config=json.dumps(TINY_POLICY), steps=20,
                           batch_size=8, log_every=5, progress=stop)
    assert not (tmp_path / "x.json").exists()


def test_sample_round_trip_and_guidance(fp, data):
    policy, out = fp
    obs = np.repeat(data[0][None, :2], 3, axis=0)
    instr = ["push the bowl forward", "pull the bowl back", "an unseen instruction"]
    a, stats = policy.sample_chunk(obs, instr, seed=4)
    assert a.shape == (3, 8, 7) and stats == {}
    back = checkpoints.load_policy(out.with_suffix(".json"))
    b, _ = back.sample_chunk(obs, instr, seed=4)
    np.testing.assert_array_equal(a, b)
    target = np.zeros((3, 8, 8))
    target[..., 3] = 1.0
    g = Guidance(eta=0.5, temperature=0.5)
    c, gstats = policy.sample_chunk(obs, instr, seed=4, guidance=g, target=target, prev_width=np.zeros(3))
    assert c.shape == a.shape and not np.allclose(a, c)
    assert gstats["loss_before"].shape == (10, 3)
    with pytest.raises(ConfigError):
        policy.sample_chunk(obs, instr, sampler="ddpm")
    with pytest.raises(ShapeError):
        policy.sample_chunk(obs[:, :1], instr)


def test_bad_checkpoints_raise_checkpoint_error(fp, tmp_path):
    _, out = fp
    with pytest.raises(CheckpointError):
        checkpoints.load_policy(tmp_path / "nothing.json")
    st = out.with_suffix(".safetensors").read_bytes()
    js = out.with_suffix(".json").read_text()
    (tmp_path / "t.safetensors").write_bytes(st[: len(st) // 3])
    (tmp_path / "t.json").write_text(js)
    with pytest.raises(CheckpointError):
        checkpoints.load_policy(tmp_path / "t.json")
    (tmp_path / "t.safetensors").write_bytes(st)
    (tmp_path / "t.json").write_text(js[:100])
    with pytest.raises(CheckpointError):
        checkpoints.load_policy(tmp_path / "t.json")
    cfg = json.loads(js)
    cfg["config"]["obs_dim"] += 1
    (tmp_path / "t.json").write_text(json.dumps(cfg))
    with pytest.raises(CheckpointError):
        checkpoints.load_policy(tmp_path / "t.json")
    with pytest.raises(CheckpointError):
        checkpoints.load_panet(out.with_suffix(".json"))


def test_panet_trains_predicts_and_is_deterministic(data, tmp_path):
    kw = dict(thresholds=THR, config=json.dumps(TINY_PANET), steps=40, batch_size=32, log_every=10, f16=False)
    a = _core.train_panet(*data, out=str(tmp_path / "a"), **kw)
    b = _core.train_panet(*data, out=str(tmp_path / "b"), **kw)
    assert (tmp_path / "a.safetensors").read_bytes() == (tmp_path / "b.safetensors").read_bytes()
    ev = checkpoints.meta(a)["training"]["eval"]
    assert len(ev["confusion"]) == 8 and ev["n"] == 20
    obs = np.repeat(data[0][None, :2], 2, axis=0)
    p = a.predict(obs, ["push the bowl forward", "zzz"])
    assert p.shape == (2, 1, 8)
    np.testing.assert_allclose(p.sum(-1), 1.0, rtol=1e-5)
    np.testing.assert_array_equal(checkpoints.load_panet(tmp_path / "a").predict(obs, ["zzz", "zzz"])[0], a.predict(obs, ["zzz", "zzz"])[0])
    c = _core.train_panet(*data, out=str(tmp_path / "c"), taxonomy="no_push_pull", **kw)
    assert c.class_names == _core.class_names("no_push_pull") and c.predict(obs, ["x", "y"]).shape == (2, 1, 6)


def test_obs_history_and_state_vector():
    obs = {"robot0_eef_pos": np.ones(3), "robot0_eef_quat": np.zeros(4), "robot0_gripper_qpos": np.zeros(2),
           "object_state": np.arange(5.0), "robot0_joint_pos": np.zeros(7)}
    h = ObsHistory(2, object_dim=7)
    h.reset(obs)
    first = h.array()
    assert first.shape == (2, 16) and np.array_equal(first[0], first[1])
    assert first[0, -2:].tolist() == [0.0, 0.0]  # object_state zero-padded to the model's width
    h.push(dict(obs, robot0_eef_pos=np.zeros(3)))
    second = h.array()
    assert np.array_equal(second[0], first[1]) and second[1, 0] == 0.0
    with pytest.raises(ConfigError):
        state_vector({"robot0_eef_pos": np.ones(3)}, object_dim=7)


def test_gemm_flops_counts_a_chunk_of_the_shipped_policy():
    """The fused kernels count their GEMMs (bench-models' FLOP column): a DDIM-10 chunk at
    B = 1 of the shipped libero_goal DP counts the same each time, and twice a DDIM-5 chunk."""
    p = checkpoints.load_policy("libero_goal", "dp")
    obs = np.zeros((1, p.n_obs_steps, p.obs_dim))

    def counted() -> int:
        before = _core.gemm_flops()
        p.sample_chunk(obs, ["open the middle drawer of the cabinet"], sampler="ddim", steps=10)
        return _core.gemm_flops() - before

    first, ten_steps = counted(), counted()
    assert first == ten_steps > 0
    before = _core.gemm_flops()
    p.sample_chunk(obs, ["open the middle drawer of the cabinet"], sampler="ddim", steps=5)
    assert 2 * (_core.gemm_flops() - before) == ten_steps  # every GEMM is in the U-Net's denoising steps
