"""DAgger on the chains: the policy until it lingers k steps on a subtask, then the expert's
completion of that subtask as one demo, from training chains and states only."""

import h5py
import numpy as np
import pytest

from prigo_harness.errors import ConfigError
from prigo_harness.kinds.chains.dagger import StopAfter, chain_dagger_episode
from prigo_harness.kinds.chains.demos import demo_chains
from prigo_harness.kinds.chains.env import load_chains
from prigo_harness.policies.checkpoints import checkpoint_path
from prigo_harness.policies.factory import policy_from_checkpoint
from prigo_harness.training.dagger import main
from prigo_harness.training.train import read_demos
from prigo_harness.vocabulary import SELECTION_CHAINS

FP = str(checkpoint_path("chains", "fp"))


def test_the_expert_finishes_the_subtask_the_policy_lingered_on():
    chain = demo_chains(load_chains(), 1)[0]
    ep = chain_dagger_episode(chain, policy_from_checkpoint(FP), init_state=11_000, seed=3, k=16, noise=0.05)
    assert ep is not None
    # The takeover came after at least k steps of one subtask, and the demo is that subtask's
    # completion: it ends on the step whose reward says so, labelled with its instruction.
    assert ep["takeover_step"] >= 16 and ep["task"] == load_chains()[chain][ep["subtask_index"]]
    assert ep["rewards"][-1] > 0 and ep["dones"][-1] == 1 and ep["dones"][:-1].sum() == 0
    n = len(ep["actions"])
    assert ep["intended_actions"].shape == (n, 7) and ep["obs"]["object_state"].shape[0] == n and ep["instruction"]


def test_a_round_is_deterministic_resumable_and_learns_from_training_states_only(tmp_path):
    args = ["--suite", "chains", "--policy", FP, "--round", "2", "--episodes", "1", "--chains", "3", "--no-progress"]
    a, b = tmp_path / "a.hdf5", tmp_path / "b.hdf5"
    assert main([*args, "--out", str(a)]) == 0 and main([*args, "--out", str(b)]) == 0
    with h5py.File(a) as fa, h5py.File(b) as fb:
        assert sorted(fa["data"]) == sorted(fb["data"]) and len(fa["data"])
        for k in fa["data"]:
            assert np.array_equal(fa["data"][k]["actions"][()], fb["data"][k]["actions"][()])
        groups = len(fa["data"])
    assert main([*args, "--out", str(a)]) == 0  # a rerun appends only what is missing: nothing
    with h5py.File(a) as f:
        assert len(f["data"]) == groups
    learned = read_demos(a, None).training_states()
    assert learned["recorded"] and min(learned["chains"]) >= SELECTION_CHAINS.stop
    assert all(20_000 <= i < 30_000 for states in learned["init_states"].values() for i in states)


def test_a_chains_round_refuses_tasks_and_an_empty_round(tmp_path):
    args = ["--suite", "chains", "--policy", FP, "--round", "1", "--episodes", "1", "--out", str(tmp_path / "d.hdf5"), "--no-progress"]
    with pytest.raises(ConfigError, match="whole chains"):
        main([*args, "--tasks", "open_drawer"])
    with pytest.raises(ConfigError, match="--chains must be"):
        main([*args, "--chains", "0"])


def test_stop_after_ends_the_episode_only_when_asked():
    import gymnasium as gym

    env = StopAfter(gym.make("CartPole-v1"), stop=lambda: env.calls >= 3)
    env.calls = 0
    env.reset(seed=0)
    for _ in range(2):
        env.calls += 1
        assert env.step(0)[3] is False
    env.calls += 1
    assert env.step(0)[3] is True and env.stopped
