"""The CALVIN-like chains: fixed chain file, preconditions, check_env, subtask progress, bad input."""

from __future__ import annotations

import gymnasium as gym
import pytest
from gymnasium.utils.env_checker import check_env

import prigo_harness.envs  # noqa: F401  (registers the ids)
from prigo_harness.kinds.chains.env import CHAIN_LENGTH, INITIAL_SYMBOLS, NUM_CHAINS, ChainEnv, generate_chains, load_chains
from prigo_harness.envs.experts import Expert
from prigo_harness.envs.spec import load_suite
from prigo_harness.errors import ConfigError


def test_chain_file_is_the_fixed_generation():
    suite = load_suite("chains")
    assert len(suite.tasks) == 24  # 6 scene subtasks + 6 per block (lift, push x2, rotate x2, place)
    chains = load_chains()
    assert len(chains) == NUM_CHAINS
    assert [tuple(c) for c in generate_chains(suite)] == list(chains)
    by_name = {t.name: t for t in suite.tasks}
    for chain in chains:
        assert len(set(chain)) == CHAIN_LENGTH
        state = dict(INITIAL_SYMBOLS)
        for name in chain:
            t = by_name[name]
            assert all(state[k] == v for k, v in t.pre), (chain, name)
            state.update(dict(t.post))


def test_chains_env_passes_check_env_and_reports_progress():
    env = gym.make("prigo/chains-v0", chain=1)
    check_env(env.unwrapped, skip_render_check=True)
    _, info = env.reset(options={"init_state": 0})
    assert info["subtasks_done"] == 0 and info["subtask"] == info["chain"][0] == "lift_green_block"
    env.close()


def test_first_subtask_expert_and_no_reset_between_subtasks():
    env = ChainEnv(chain=1)  # lift_green_block, then open_drawer
    _, info = env.reset(options={"init_state": 0})
    expert = Expert(env)
    rewards = 0.0
    for _ in range(2 * env.step_budget):
        _, r, term, trunc, info = env.step(expert.act())
        rewards += r
        if info["subtasks_done"] == 2 or term or trunc:
            break
    assert info["subtasks_done"] == 2 and rewards == 2.0
    assert info["subtask"] == "rotate_blue_block_left"
    env.close()


def test_bad_chain_and_subtask_raise_config_error():
    with pytest.raises(ConfigError, match=rf"\[0, {NUM_CHAINS}\)"):
        ChainEnv(chain=NUM_CHAINS)
    env = ChainEnv(chain=0)
    with pytest.raises(ConfigError, match="valid tasks"):
        env.subtask("fly")
    with pytest.raises(ConfigError, match=rf"\[0, {NUM_CHAINS}\)"):
        env.reset(options={"chain": -1})
    env.close()
