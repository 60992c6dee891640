"""Shared fixtures: tiny synthetic checkpoints and the serial reference run of the
runner tests, which the Ray tests compare against.

The helpers (:func:`run_args`, :func:`measured`) are plain functions, imported by the
test modules with ``from conftest import ...``.
"""

import json

import numpy as np
import pytest

from prigo_harness import _core
from prigo_harness.policies.obs import PROPRIO_DIM
from prigo_harness.run.runner import main

SUITE = "libero_goal"
OBS_DIM = PROPRIO_DIM + 24
TINY_POLICY = json.dumps({"unet": {"down_dims": [16, 32], "time_embed_dim": 16, "n_groups": 4}, "text_dim": 8})
TINY_PANET = json.dumps({"width": 16, "heads": 2, "queries": 2, "qformer_layers": 1, "text_layers": 1, "head_hidden": 32, "state_tokens": 2})


@pytest.fixture(scope="session")
def checkpoints(tmp_path_factory):
    """fp + PANet(full) for libero_goal, trained for a few steps on synthetic demos."""
    root = tmp_path_factory.mktemp("ckpt")
    (root / SUITE).mkdir()
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(60, OBS_DIM))
    actions = np.clip(rng.normal(size=(60, 7)) * 0.5, -1, 1)
    actions[:, 6] = np.where(np.arange(60) % 30 < 15, -1.0, 1.0)
    ends, instr = [30, 60], ["open the top drawer of the cabinet", "press the button"]
    _core.train_policy(obs, actions, ends, instr, kind="flow", out=str(root / SUITE / "fp"), config=TINY_POLICY, steps=3, batch_size=8)
    _core.train_panet(obs, actions, ends, instr, out=str(root / SUITE / "panet_full"), thresholds=(0.1, 0.15, 0.5), config=TINY_PANET, steps=3, batch_size=8)
    return root


def run_args(out, ckpt, *extra):
    """`run` arguments of the reference config: 2 tasks x 1 init state x fp x 2 arms."""
    return ["--suites", SUITE, "--tasks", "0,3", "--episodes", "1", "--policies", "fp", "--step-budget", "24",
            "--out", str(out), "--checkpoints", str(ckpt), "--no-progress", *extra]


def measured(records):
    """Records without their timings, as a comparable set."""
    drop = {"wall_s", "sample_ms"}
    return sorted(json.dumps({k: v for k, v in r.items() if k not in drop}, sort_keys=True) for r in records)


@pytest.fixture(scope="session")
def serial_run(tmp_path_factory, checkpoints):
    """The reference config run with one worker, in this process."""
    out = tmp_path_factory.mktemp("serial")
    assert main(run_args(out, checkpoints, "--workers", "1")) == 0
    return out
