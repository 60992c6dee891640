"""DAgger for the chains: the policy runs a chain until it has spent ``k`` steps on one
subtask without completing it, then the re-entrant expert finishes that subtask from
where the policy left the scene, and the expert's part is one subtask demo.

Why "``k`` steps on one subtask": the chains' policies fail where they linger. On Table
3's evaluation chains FP pushes or turns the green block part of the way (2-4 cm of the
10, 5-30 degrees of the 60) and stays there until the subtask's 360 steps run out, also
as a chain's first subtask from a fresh scene (``docs/reference_policies.md``). A takeover
after ``k`` steps of the current subtask (``k`` drawn per episode, a whole number of
chunks up to ``max_takeover`` of the budget) lands on the subtasks the policy is slow at,
at the states it reached there; the subtasks it completes within ``k`` steps pass by.

Chain ``i`` of round ``r`` is the ``i``-th of the demos' own order
(:func:`~prigo_harness.kinds.chains.demos.demo_chains`: training chains, never an
evaluation or selection one), from training init state ``TRAINING_INIT_START + r *
DAGGER_ROUND_STRIDE + i``; ``episodes`` per subtask of the suite make ``episodes x 24`` chains per
round. :mod:`prigo_harness.training.dagger` parses the command and calls the chains kind's
``dagger`` entry point, :func:`chains_dagger_main`.

Example (a two-step policy, one chain: the policy's steps, then the expert on its subtask):
    >>> import tempfile, h5py
    >>> from pathlib import Path
    >>> from prigo_harness.training import demos, train
    >>> from prigo_harness.training.dagger import main
    >>> d = Path(tempfile.mkdtemp())
    >>> demos.main(["--suite", "chains", "--episodes", "1", "--out", str(d), "--no-progress"])
    0
    >>> train.main_policy(["--suite", "chains", "--kind", "flow", "--demos", str(d), "--out", str(d / "fp"),
    ...                    "--steps", "2", "--no-progress"])
    0
    >>> main(["--suite", "chains", "--policy", str(d / "fp"), "--round", "1", "--episodes", "1", "--chains", "1",
    ...       "--out", str(d / "dagger.hdf5"), "--no-progress"])
    0
    >>> with h5py.File(d / "dagger.hdf5") as f:
    ...     g = f["data/demo_0"]
    ...     int(g.attrs["init_state"]), int(g.attrs["takeover_step"]) % 8, bool(g["dones"][-1]), g.attrs["chain"] >= 1050
    (11000, 0, True, True)
"""

from __future__ import annotations

import argparse
import sys
from typing import Any, Optional

import gymnasium as gym
import numpy as np

from ...errors import ConfigError, SimulationError
from ...vocabulary import CHAIN_SUITE, DEFAULT_THRESHOLDS


class StopAfter(gym.Wrapper):
    """``env`` whose episode the harness's rollout ends (``truncated``) once ``stop()``
    holds after a step; ``stopped`` says whether that, not the env, ended it."""

    def __init__(self, env: gym.Env, stop: Any) -> None:
        super().__init__(env)
        self.stop, self.stopped = stop, False

    def step(self, action: Any) -> tuple[Any, Any, bool, bool, dict]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        if not (terminated or truncated) and self.stop():
            self.stopped = truncated = True
        return obs, reward, terminated, truncated, info


def chain_dagger_episode(chain: int, policy: Any, init_state: int, seed: int, k: int, noise: float) -> Optional[dict[str, Any]]:
    """The policy on ``chain`` from ``init_state`` (unguided) until it has spent ``k``
    steps on one subtask, then a fresh expert finishing that subtask, recorded as a demo
    (its noisy executed and intended actions); None when there is nothing to learn (the
    policy completed the chain or ran a subtask out of steps first, or left it impossible)
    or the expert failed."""
    from ... import envs
    from ...envs.experts import Expert
    from ...envs.experts.takeover import Resume, impossible
    from ...policies.wrapper import PrimitiveGuidanceWrapper
    from ...rollout import rollout
    from ...training.demos import record_expert

    env = envs.make(CHAIN_SUITE, chain=chain)
    raw = env.unwrapped
    w = StopAfter(PrimitiveGuidanceWrapper(env, policy, n_action_steps=policy.n_action_steps), lambda: raw.steps >= k)
    last: dict[str, Any] = {}

    def keep(t: Any) -> None:
        last["obs"], last["info"] = t.next_obs, t.info

    try:
        rollout(w, seed=seed, init_state=init_state, chain=chain, on_step=keep)
        if not w.stopped or impossible(raw):
            return None
        subtask, index, instruction, took = raw.current.name, int(raw.subtask_index), raw.instruction(), int(raw.steps)
        expert = Expert(raw, noise=noise, seed=seed, takeover=True)
        ep = record_expert(Resume(env, last["obs"], last["info"], until_reward=True), expert, seed=None)
    except SimulationError:  # the policy's or the expert's motion broke the physics
        return None
    finally:
        w.close()
    if not len(ep["rewards"]) or ep["rewards"][-1] <= 0:  # the expert did not complete the subtask
        return None
    return {**ep, "success": True, "task": subtask, "subtask_index": index, "instruction": instruction, "takeover_step": took}


def chains_dagger_main(a: argparse.Namespace) -> int:
    """One DAgger round on the chains (``training.dagger``'s parsed arguments)."""
    import h5py
    from tqdm import tqdm

    from ...envs.spec import DAGGER_ROUND_STRIDE, TRAINING_INIT_START, load_suite
    from ...policies.factory import policy_from_checkpoint
    from ...envs.experts.takeover import takeover_steps
    from ...training.demos import append_demo, dagger_header, label_actions, write_total
    from .demos import demo_chains
    from .env import load_chains

    if a.tasks:
        raise ConfigError("--tasks: a chains DAgger round runs whole chains (--chains sets how many)")
    spec = load_suite(CHAIN_SUITE)
    chains = load_chains()
    n = a.chains if a.chains is not None else a.episodes * len(spec.tasks)
    order = demo_chains(chains, len(chains))
    if not 1 <= n <= len(order):
        raise ConfigError(f"--chains must be in [1, {len(order)}], got {n}")
    policy = policy_from_checkpoint(a.policy)
    first = TRAINING_INIT_START + a.round * DAGGER_ROUND_STRIDE
    budget = a.step_budget or spec.step_budget
    thr = DEFAULT_THRESHOLDS._asdict()
    a.out.parent.mkdir(parents=True, exist_ok=True)
    bar = tqdm(total=n, desc=f"dagger {CHAIN_SUITE} round {a.round}", disable=a.no_progress, file=sys.stderr)
    with h5py.File(a.out, "a") as f:
        data = f.require_group("data")
        dagger_header(data, CHAIN_SUITE, thr, a.policy)
        # A chain that added nothing leaves no group: a rerun after a kill tries it again,
        # with the same seeds, so it adds nothing again.
        done = {int(g.attrs["init_state"]) for g in data.values()}
        for i in range(n):
            chain, init = order[i], first + i
            seed = a.seed * 100_003 + chain * 1009 + a.round * 101 + i
            bar.update(1)
            if init in done:
                continue
            k = takeover_steps(seed, a.max_takeover, budget, policy.n_action_steps)
            ep = chain_dagger_episode(chain, policy, init, seed, k, a.noise)
            if ep is None:
                continue
            labels = label_actions(ep["intended_actions"].astype(np.float64), **thr)
            append_demo(f, ep, labels, {"task": ep["task"], "instruction": ep["instruction"], "chain": chain,
                                        "subtask_index": ep["subtask_index"], "init_state": init, "success": True,
                                        "noise": a.noise, "seed": seed, "round": a.round,
                                        "takeover_step": ep["takeover_step"], "policy": str(a.policy)})
        write_total(data)
    bar.close()
    print(f"wrote {a.out}", file=sys.stderr)
    return 0
