"""Camera observations: LIBERO's views rendered into the observations in LeRobot's LIBERO
convention (robosuite's own camera observations, unflipped), for runs of policies that see;
state-only runs render nothing, and cameras change no episode of a state policy."""

import json

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from prigo_harness import envs
from prigo_harness.envs.cameras import CONVENTION, check_cameras
from prigo_harness.errors import ConfigError


def test_images_are_robosuites_own_camera_observations():
    # render=True makes robosuite render its agentview observable itself (use_camera_obs);
    # the harness's env flips that one upright for videos, and the camera wrapper must hand
    # on robosuite's unflipped array, as LeRobot's LiberoEnv does.
    env = envs.make("libero_goal", task=0, render=True, cameras=("agentview", "wrist"), image_size=128)
    obs, _ = env.reset(seed=0, options={"init_state": 0})
    for _ in range(3):
        obs, *_ = env.step(np.zeros(7))
    raw = env.unwrapped.sim_env._get_observations(force_update=True)["agentview_image"]
    assert obs["agentview_image"].dtype == np.uint8 and obs["agentview_image"].shape == (128, 128, 3)
    assert np.array_equal(obs["agentview_image"], raw)
    # The rows are in OpenGL order: the bottom of the view first. The table fills the
    # lower half of agentview; upright, the wall and the sky are above it, so the two
    # orders differ, and the upright image is the row flip.
    upright = env.unwrapped.render()  # the env's own, flipped for people
    assert np.array_equal(upright, raw[::-1]) and not np.array_equal(upright, raw)
    wrist = obs["robot0_eye_in_hand_image"]
    assert wrist.shape == (128, 128, 3) and not np.array_equal(wrist, obs["agentview_image"])
    assert "OpenGL" in CONVENTION and "LiberoEnv" in CONVENTION
    env.close()


def test_the_wrapped_env_passes_gymnasiums_checks_and_bad_cameras_are_config_errors():
    env = envs.make("libero_goal", task=0, cameras=("wrist",), image_size=24, step_budget=5)
    check_env(env, skip_render_check=True)
    env.close()
    chain = envs.make("chains", chain=0, cameras=("agentview",), image_size=16, step_budget=2)
    obs, _ = chain.reset(seed=0, options={"init_state": 0})
    assert obs["agentview_image"].shape == (16, 16, 3)
    chain.close()
    for cams, size, says in [(("front",), 64, "unknown camera"), (("wrist", "wrist"), 64, "twice"), (("wrist",), 1024, "16..512")]:
        with pytest.raises(ConfigError, match=says):
            check_cameras(cams, size)
    with pytest.raises(ConfigError, match="renders no camera"):
        envs.make("metaworld_mt10", task=0, cameras=("agentview",))


def test_a_run_with_cameras_records_the_same_episodes_of_a_state_policy(checkpoints, tmp_path):
    from conftest import run_args, measured

    from prigo_harness.run.records import MANIFEST, RECORDS, read_records
    from prigo_harness.run.runner import main

    plain, seen = tmp_path / "plain", tmp_path / "cameras"
    assert main(run_args(plain, checkpoints, "--workers", "1")) == 0
    assert main(run_args(seen, checkpoints, "--workers", "1", "--cameras", "agentview,wrist", "--image-size", "32")) == 0
    assert measured(read_records(seen / RECORDS)) == measured(read_records(plain / RECORDS))
    a, b = (json.loads((d / MANIFEST).read_text()) for d in (plain, seen))
    assert "observation" not in a["protocol"] and "cameras" not in a["config"]
    assert b["protocol"]["observation"]["cameras"] == {"agentview": "agentview_image", "wrist": "robot0_eye_in_hand_image"}
    assert b["config"]["cameras"] == ["agentview", "wrist"] and a["config_hash"] != b["config_hash"]
    assert main(run_args(tmp_path / "bad", checkpoints, "--cameras", "front")) == 2
    assert main(run_args(tmp_path / "bad2", checkpoints, "--cameras", "wrist", "--image-size", "9")) == 2
