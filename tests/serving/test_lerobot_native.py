"""LeRobot DiffusionPolicy checkpoints run natively (``_core.LeRobotPolicy``, no torch):
chunks equal torch's ``generate_actions`` on random-init policies of several shapes and
on the issue-16 checkpoint, from the same initial and per-step noise (fixtures made once
in the policy environment by ``tests/fixtures/lerobot_native/generate.py``); bad
checkpoints are typed errors naming the tensor or option; the chunk policy keeps
LeRobot's observation queue and guides like the native policies."""

import json
import shutil
import struct
from pathlib import Path

import numpy as np
import pytest

from prigo_harness import _core, method
from prigo_harness.errors import CheckpointError
from prigo_harness.policies.lerobot_native import LeRobotNativePolicy

FIXTURES = Path(__file__).parents[1] / "fixtures" / "lerobot_native"
ISSUE16 = Path(__file__).parents[2] / "checkpoints" / "lerobot" / "libero_goal_dp"
CASES = sorted(p.name for p in FIXTURES.iterdir() if (p / "case.npz").is_file())
TOL = 1e-4


def core_stream(seed, n):
    """The first n normals of the core's stream for ``seed`` (what its DDPM draws per step)."""
    return method.Sampler.flow_euler(steps=1).sample(lambda x, t: np.zeros_like(x), batch=n, horizon=1, action_dim=1, seed=seed,
                                                   float32=False).sample.reshape(-1)


def check_equal(model, case):
    seed = int(case["seed"])
    per_step = case["per_step"]
    if per_step.size:  # the noise diffusers was handed is the core's stream for the seed
        np.testing.assert_array_equal(per_step.reshape(-1), core_stream(seed, per_step.size).astype(np.float32))
    chunk, _ = model.sample_chunk(case["obs"].astype(np.float64), seed=seed, noise=case["noise"].astype(np.float64))
    first = model.n_obs_steps - 1
    actions = chunk[:, first:first + model.n_action_steps]
    assert actions.shape == case["actions"].shape
    assert np.abs(actions - case["actions"]).max() < TOL, np.abs(actions - case["actions"]).max()
    assert np.abs(chunk - case["chunk"]).max() < TOL, np.abs(chunk - case["chunk"]).max()
    return chunk


def test_fixtures_cover_the_shapes_of_the_issue():
    cfgs = [json.loads((FIXTURES / c / "config.json").read_text()) for c in CASES]
    assert {c["noise_scheduler_type"] for c in cfgs} == {"DDPM", "DDIM"}
    assert {c["clip_sample"] for c in cfgs} == {True, False}
    assert {c["use_film_scale_modulation"] for c in cfgs} == {True, False}
    assert {c["prediction_type"] for c in cfgs} == {"epsilon", "sample"}
    assert len({tuple(c["down_dims"]) for c in cfgs}) >= 3 and len({c["n_obs_steps"] for c in cfgs}) == 3


@pytest.mark.parametrize("name", CASES)
def test_random_init_chunks_equal_torchs_generate_actions(name):
    model = _core.LeRobotPolicy.load(str(FIXTURES / name))
    case = np.load(FIXTURES / name / "case.npz")
    chunk = check_equal(model, case)
    if model.sampler == "ddpm":  # the per-step noise matters: another seed, another chunk
        other, _ = model.sample_chunk(case["obs"].astype(np.float64), seed=int(case["seed"]) + 1,
                                      noise=case["noise"].astype(np.float64))
        assert np.abs(other - chunk).max() > 1e-3


def test_the_issue16_checkpoint_equals_torch():
    model = _core.LeRobotPolicy.load(str(ISSUE16))
    assert (model.sampler, model.steps, model.obs_dims) == ("ddim", 10, (9, 24))
    check_equal(model, np.load(FIXTURES / "issue16.npz"))


# ------------------------------------------------------------ bad checkpoints
def read_safetensors(path):
    raw = path.read_bytes()
    n = struct.unpack("<Q", raw[:8])[0]
    header = json.loads(raw[8:8 + n])
    header.pop("__metadata__", None)
    out = {}
    for k, v in header.items():
        a, b = v["data_offsets"]
        out[k] = np.frombuffer(raw[8 + n + a:8 + n + b], dtype=np.float32).reshape(v["shape"])
    return out


def write_safetensors(path, tensors):
    header, blobs, off = {}, [], 0
    for k, v in tensors.items():
        b = np.ascontiguousarray(v, dtype=np.float32).tobytes()
        header[k] = {"dtype": "F32", "shape": list(v.shape), "data_offsets": [off, off + len(b)]}
        blobs.append(b)
        off += len(b)
    h = json.dumps(header).encode()
    path.write_bytes(struct.pack("<Q", len(h)) + h + b"".join(blobs))


@pytest.fixture
def ckpt(tmp_path):
    out = tmp_path / "ckpt"
    shutil.copytree(FIXTURES / "ddim20_sample_bias", out)
    return out


def edit_weights(ckpt, fn):
    w = read_safetensors(ckpt / "model.safetensors")
    fn(w)
    write_safetensors(ckpt / "model.safetensors", w)


def edit_config(ckpt, **changes):
    cfg = json.loads((ckpt / "config.json").read_text())
    cfg.update(changes)
    (ckpt / "config.json").write_text(json.dumps(cfg))


def test_the_safetensors_helpers_round_trip(ckpt):
    edit_weights(ckpt, lambda w: None)
    check_equal(_core.LeRobotPolicy.load(str(ckpt)), np.load(FIXTURES / "ddim20_sample_bias" / "case.npz"))


def test_missing_unknown_and_misshapen_tensors_are_named(ckpt):
    name = "diffusion.unet.mid_modules.1.conv2.block.0.weight"
    edit_weights(ckpt, lambda w: w.pop(name))
    with pytest.raises(CheckpointError, match=f"missing.*{name}"):
        _core.LeRobotPolicy.load(str(ckpt))
    edit_weights(ckpt, lambda w: w.update({name: np.zeros((8, 8, 3)), "diffusion.unet.extra.weight": np.zeros(2)}))
    with pytest.raises(CheckpointError, match=r"unknown \[\"diffusion.unet.extra.weight\"\]"):
        _core.LeRobotPolicy.load(str(ckpt))
    up = "diffusion.unet.up_modules.0.2.weight"
    edit_weights(ckpt, lambda w: (w.pop("diffusion.unet.extra.weight"), w.update({up: np.zeros((8, 8, 3))})))
    with pytest.raises(CheckpointError, match=rf"{up} has shape \[8, 8, 3\].*needs \[8, 8, 4\]"):
        _core.LeRobotPolicy.load(str(ckpt))


@pytest.mark.parametrize("changes, message", [
    ({"prediction_type": "v_prediction"}, 'prediction_type: unknown prediction type "v_prediction"'),
    ({"noise_scheduler_type": "DPMSolver"}, "noise_scheduler_type = \"DPMSolver\""),
    ({"beta_schedule": "sigmoid"}, 'beta_schedule: unknown beta schedule "sigmoid"'),
    ({"type": "act"}, "only LeRobot's DiffusionPolicy"),
    ({"horizon": 6}, "horizon = 6 is not a positive multiple"),
    ({"down_dims": [4, 8, 8]}, r"down_dims\[0\] = 4 must be a multiple of 8"),
    ({"n_groups": 3}, "n_groups = 3 does not divide"),
])
def test_unsupported_options_are_refused_by_name(ckpt, changes, message):
    edit_config(ckpt, **changes)
    with pytest.raises(CheckpointError, match=message):
        _core.LeRobotPolicy.load(str(ckpt))


def test_image_checkpoints_point_to_the_policy_server(ckpt):
    cfg = json.loads((ckpt / "config.json").read_text())
    cfg["input_features"]["observation.images.top"] = {"type": "VISUAL", "shape": [3, 96, 96]}
    (ckpt / "config.json").write_text(json.dumps(cfg))
    with pytest.raises(CheckpointError, match="image features.*lerobot-server:DIR.*serve --lerobot"):
        LeRobotNativePolicy.load(str(ckpt))


def test_missing_statistics_and_files_are_checkpoint_errors(ckpt, tmp_path):
    stats = ckpt / "policy_preprocessor_step_3_normalizer_processor.safetensors"
    s = read_safetensors(stats)
    s.pop("observation.state.min")
    write_safetensors(stats, s)
    with pytest.raises(CheckpointError, match="observation.state.min is missing"):
        _core.LeRobotPolicy.load(str(ckpt))
    (ckpt / "policy_postprocessor.json").unlink()
    with pytest.raises(CheckpointError, match="policy_postprocessor.json"):
        _core.LeRobotPolicy.load(str(ckpt))
    with pytest.raises(CheckpointError, match="not a LeRobot from_pretrained folder"):
        LeRobotNativePolicy.load(str(tmp_path / "nowhere"))
    (ckpt / "model.safetensors").write_bytes(b"\x00" * 5)
    with pytest.raises(CheckpointError):
        LeRobotNativePolicy.load(str(ckpt))


# ------------------------------------------------------------ the chunk policy
def env_obs(rng):
    return {"robot0_eef_pos": rng.normal(size=3), "robot0_eef_quat": np.array([0, 0, 0, 1.0]),
            "robot0_gripper_qpos": rng.normal(size=2) * 0.01, "object_state": rng.normal(size=20)}


def test_the_chunk_policy_keeps_lerobots_queue_and_aligns_the_chunk():
    p = LeRobotNativePolicy.load(str(ISSUE16))
    rng = np.random.default_rng(0)
    obs = [env_obs(rng) for _ in range(3)]
    noise = rng.standard_normal((16, 7))
    p.reset(obs[0])
    first, _ = p.sample_chunk(obs[0], "", noise, seed=3)
    row = lambda o: np.concatenate([o["robot0_eef_pos"], o["robot0_eef_quat"], o["robot0_gripper_qpos"], o["object_state"],
                                    np.zeros(4)]).astype(np.float32)
    direct, _ = p.model.sample_chunk(np.stack([row(obs[0])] * 2)[None].astype(np.float64), seed=3, noise=noise[None])
    assert first.shape == (15, 7)  # executed from n_obs_steps - 1
    np.testing.assert_array_equal(first, direct[0, 1:])
    twin = p.fork()  # its own queue: a fresh episode
    p.observe(obs[1])
    p.observe(obs[2])
    later, _ = p.sample_chunk(obs[2], "", noise, seed=3)
    direct, _ = p.model.sample_chunk(np.stack([row(obs[1]), row(obs[2])])[None].astype(np.float64), seed=3, noise=noise[None])
    np.testing.assert_array_equal(later, direct[0, 1:])
    twin.reset(obs[0])
    np.testing.assert_array_equal(twin.sample_chunk(obs[0], "", noise, seed=3)[0], first)
    assert p.identity["model_sha256"] == twin.identity["model_sha256"] and p.identity["runtime"] == "native"


def test_the_chunk_policy_guides_toward_a_target():
    p = LeRobotNativePolicy.load(str(ISSUE16))
    rng = np.random.default_rng(1)
    obs = env_obs(rng)
    noise = rng.standard_normal((16, 7))
    g = method.Guidance(eta=0.5)
    target = np.full((16, g.n_classes), 1e-3)
    target[:, 0] = 1.0
    target /= target.sum(1, keepdims=True)
    p.reset(obs)
    plain, none = p.sample_chunk(obs, "", noise, seed=0)
    p.reset(obs)
    guided, stats = p.sample_chunk(obs, "", noise, seed=0, guidance=g, target=target, prev_width=0.04)
    assert none == {} and len(stats["step"]) == 10
    assert np.abs(guided - plain).max() > 1e-6
    p.reset(obs)
    zero, _ = p.sample_chunk(obs, "", noise, seed=0, guidance=g.with_eta(0.0), target=target, prev_width=0.04)
    np.testing.assert_array_equal(zero, plain)


# ------------------------------------------------------------ run --policies NAME=lerobot:DIR
def run_native(out, ckpt, policy_dir, *extra):
    from prigo_harness.run.runner import main

    return main(["--suites", "libero_goal", "--tasks", "0", "--episodes", "1", "--policies", f"lerobot=lerobot:{policy_dir}",
                 "--step-budget", "24", "--workers", "1", "--out", str(out), "--checkpoints", str(ckpt), "--no-progress", *extra])


def test_run_uses_the_checkpoint_in_process_with_paired_guided_arms(checkpoints, tmp_path):
    from prigo_harness.run.records import RECORDS, read_records

    out = tmp_path / "run"
    assert run_native(out, checkpoints, ISSUE16) == 0
    recs = {r["arm"]: r for r in read_records(out / RECORDS)}
    assert sorted(recs) == ["nopg", "pg"] and not any("error" in r for r in recs.values())
    assert recs["nopg"]["steps"] == recs["pg"]["steps"] == 24 and recs["pg"]["chunks"] == 3
    assert recs["pg"]["loss_after"] < recs["pg"]["loss_before"]
    man = json.loads((out / "manifest.json").read_text())
    entry = man["checkpoints"]["libero_goal/lerobot"]
    assert entry["checkpoint"] == str(ISSUE16) and entry["identity"]["runtime"] == "native"
    assert man["config"]["servers"] == [f"lerobot=lerobot:{ISSUE16}"]
    assert run_native(out, checkpoints, ISSUE16, "--resume") == 0  # the same checkpoint: nothing left to do
    assert len(read_records(out / RECORDS)) == 2


def test_run_refuses_an_image_checkpoint_before_anything_is_written(checkpoints, ckpt, tmp_path, capsys):
    cfg = json.loads((ckpt / "config.json").read_text())
    cfg["input_features"]["observation.image"] = {"type": "VISUAL", "shape": [3, 96, 96]}
    (ckpt / "config.json").write_text(json.dumps(cfg))
    out = tmp_path / "none"
    assert run_native(out, checkpoints, ckpt) == 2
    assert "lerobot-server:DIR" in capsys.readouterr().err and not out.exists()


def test_the_benchmark_compares_both_sides_on_the_same_chunks(tmp_path):
    import policy_env

    if not policy_env.available():
        pytest.skip(policy_env.SKIP_REASON)
    from prigo_harness.bench import lerobot_native as bench_lerobot_native

    out = tmp_path / "bench.md"
    assert bench_lerobot_native.main(["--rounds", "1", "--iters", "1", "--out", str(out)]) == 0
    text = out.read_text()
    rows = [line for line in text.splitlines() if line.startswith(("| DDIM", "| DDPM"))]
    assert [r.split(" | ")[:2] for r in rows] == [["| DDIM-10", "1"], ["| DDIM-10", "8"], ["| DDPM-100", "1"], ["| DDPM-100", "8"]]
    agree = [float(x) for x in text.split("agree within ")[1].split(" (B = 1) and ")[0:1] + [text.split(" (B = 1) and ")[1].split(" ")[0]]]
    assert max(agree) < 1e-4
