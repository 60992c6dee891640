"""The LeRobot DiffusionPolicy adapter (server side, run in the policy environment) and
the plain-torch example policy: fidelity to LeRobot's own sampling, the scheduler
mapping, and the example in-process and through the server."""

import json

import numpy as np
import pytest
import policy_env

from prigo_harness.serving.client import RemotePolicy
from prigo_harness.serving.observation import features

pytestmark = pytest.mark.skipif(not policy_env.available(), reason=policy_env.SKIP_REASON)


@pytest.fixture(scope="module")
def checks():
    """One policy-environment process for the fidelity and the mapping checks."""
    return json.loads(policy_env.run("checks"))


def test_unguided_chunks_equal_lerobots_generate_actions(checks):
    # Random-init tiny DPs, DDIM-10 and DDPM-100, two episodes each with a 2-step history:
    # the same initial noise (and for DDPM the core's per-step noise) in both loops.
    worst = checks["fidelity"]
    assert worst["DDIM"] < 1e-5 and worst["DDPM"] < 1e-5, worst
    assert worst["DDPM"] > 0  # float32 torch against the core's float64: not the same code path


def test_a_vision_dp_chunk_equals_lerobots_generate_actions(checks):
    # Its ResNet encoder, crop and image normalisation, loaded back from save_pretrained;
    # the images sent as the cameras render them and turned into its input by LeRobot's
    # own preprocess_observation and LiberoProcessorStep.
    assert 0 < checks["vision"] < 1e-5, checks["vision"]


def test_scheduler_mapping_matches_diffusers_and_refuses_what_the_core_lacks(checks):
    out = checks["mapping"]
    for name in ("DDPMScheduler-100", "DDPMScheduler-20", "DDIMScheduler-10"):
        ours, theirs = out[name]
        assert ours == theirs, name
    assert "set_alpha_to_one = False" in out["refused"]


def test_the_torch_example_in_process_equals_served(tmp_path):
    obs = {"robot0_eef_pos": np.array([0.1, 0.2, 1.0]), "robot0_eef_quat": np.array([0, 0, 0, 1.0]),
           "robot0_gripper_qpos": np.array([0.04, -0.04]), "object_state": np.linspace(0, 1, 8)}
    noise = np.random.default_rng(2).standard_normal((16, 7)).astype(np.float32)
    with policy_env.serve("--policy", "prigo_harness.serving.torch_example:make") as (_, url):
        p = RemotePolicy(url)
        p.reset(obs)
        served, _ = p.sample_chunk(obs, "", noise, seed=4)
        feats = {k: v.tolist() for k, v in features(obs, p.spec).items()}
    f = tmp_path / "in.json"
    f.write_text(json.dumps({"obs": feats, "noise": noise.tolist()}))
    in_process = np.array(json.loads(policy_env.run("torch-example", str(f))))
    assert served.shape == (16, 7) and np.abs(served).max() > 0
    np.testing.assert_array_equal(served, in_process)
