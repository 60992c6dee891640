"""CALVIN-like five-step chains: one scene, consecutive subtasks without resets.

The scene and subtasks are ``suites/chains.toml``; the fixed chains are
``suites/chains.json``, generated once by :func:`generate_chains` (seed
:data:`CHAIN_SEED`): from the initial symbolic state (drawer closed, sliding door right,
light off, blocks on the table) each step draws uniformly among the subtasks whose
preconditions hold and that the chain has not used yet, then applies its effects.

:class:`ChainEnv` runs one chain: each subtask's success compares the state at the
subtask's start with the current state (CALVIN's task oracle); a completed subtask gives
reward 1 and starts the next one with a fresh step budget (360); the episode terminates
after the fifth subtask and truncates at the first subtask that runs out of steps.
``info`` adds ``subtask``, ``subtask_index``, ``subtasks_done`` and ``chain``.

Example:
    >>> from prigo_harness import envs
    >>> env = envs.make("chains", chain=0)
    >>> obs, info = env.reset(options={"init_state": 0})
    >>> info["subtasks_done"], len(info["chain"]), info["subtask"] == info["chain"][0]
    (0, 5, True)
    >>> env.close()

Regenerate the data file (only if the subtask set changes):
    ``python -m prigo_harness.kinds.chains.env --generate``
"""

from __future__ import annotations

import argparse
import json
from functools import cache
from typing import Any, SupportsFloat

import numpy as np
from gymnasium.utils import RecordConstructorArgs

from ...errors import ConfigError
from ...vocabulary import CHAIN_LENGTH, CHAIN_SUITE, DEFAULT_STEPPING
from ...envs import predicates as P
from ...envs.gym_env import SuiteEnv
from ...envs.spec import SuiteSpec, TaskSpec, load_suite, suites_dir

#: Chains in ``suites/chains.json``: ``vocabulary.EVALUATION_CHAINS``, then
#: ``SELECTION_CHAINS``, and the demos take theirs from the rest (``demos.demo_chains``).
NUM_CHAINS = 2000
CHAIN_SEED = 20240607
INITIAL_SYMBOLS = {"drawer": "closed", "slider": "right", "light": "off", "red": "table", "green": "table", "blue": "table"}
LIGHT_ON = (1.0, 0.9, 0.2, 1.0)
LIGHT_OFF = (0.4, 0.4, 0.4, 1.0)


def generate_chains(suite: SuiteSpec, n: int = NUM_CHAINS, seed: int = CHAIN_SEED) -> list[list[str]]:
    """``n`` chains of :data:`CHAIN_LENGTH` subtask names with valid preconditions, no repeats."""
    rng = np.random.default_rng(seed)
    chains = []
    while len(chains) < n:
        state, chain = dict(INITIAL_SYMBOLS), []
        for _ in range(CHAIN_LENGTH):
            ok = [t for t in suite.tasks if t.name not in chain and all(state[k] == v for k, v in t.pre)]
            if not ok:
                break
            t = ok[int(rng.integers(len(ok)))]
            chain.append(t.name)
            state.update(dict(t.post))
        if len(chain) == CHAIN_LENGTH:
            chains.append(chain)
    return chains


@cache
def load_chains() -> tuple[tuple[str, ...], ...]:
    """The fixed chains from ``suites/chains.json``."""
    with open(suites_dir() / "chains.json") as f:
        return tuple(tuple(c) for c in json.load(f)["chains"])


class ChainEnv(SuiteEnv):
    """One CALVIN-like chain of five subtasks (see the module docstring).

    Args:
        chain: index into the fixed chains (``reset(options={"chain": i})`` overrides it).
        variant: ``"nominal"`` or ``"shifted"``.
        render: add ``agentview_image`` observations.
        step_budget: steps per subtask (default 360, CALVIN's).
    """

    def __init__(
        self, chain: int = 0, variant: str = "nominal", render: bool = False, step_budget: int | None = None,
        stepping: str = DEFAULT_STEPPING,
    ) -> None:
        self.chains = load_chains()
        self.chain_index = self._check_chain(chain)
        self.subtask_index = 0
        self.completed_now = 0
        super().__init__(CHAIN_SUITE, 0, variant=variant, render=render, step_budget=step_budget, stepping=stepping)
        # Record this class's own arguments (SuiteEnv recorded suite/task).
        RecordConstructorArgs.__init__(
            self, chain=chain, variant=variant, render=render, step_budget=step_budget, stepping=stepping
        )
        for t in self.suite.tasks:
            P.validate(t.success, [o.name for o in self.scene_specs])
        self._bulb = self.sim_env.sim.model.geom_name2id(f"{self.sim_env.mj_objects['lamp'].naming_prefix}bulb")

    def _check_chain(self, chain: Any) -> int:
        if isinstance(chain, bool) or not isinstance(chain, (int, np.integer)) or not 0 <= chain < len(self.chains):
            raise ConfigError(f"chain must be an integer in [0, {len(self.chains)}), got {chain!r}")
        return int(chain)

    def subtask(self, name: str) -> TaskSpec:
        """A subtask by name; unknown names raise :class:`ConfigError` listing the valid ones."""
        return self.suite.task(name)

    @property
    def current(self) -> TaskSpec:
        names = self.chains[self.chain_index]
        return self.subtask(names[min(self.subtask_index, CHAIN_LENGTH - 1)])

    # SuiteEnv hooks: the current subtask defines success, plan and instruction.
    def success_predicates(self) -> tuple[tuple[Any, ...], ...]:
        return self.current.success

    def plan(self) -> tuple[tuple[Any, ...], ...]:
        return self.current.plan

    def instruction(self) -> str:
        return self.current.instruction

    def toggles_light(self) -> bool:
        return True

    def extra_info(self) -> dict[str, Any]:
        return {
            "task": self.current.name,
            "subtask": self.current.name,
            "subtask_index": self.subtask_index,
            "subtasks_done": self.subtask_index,
            "chain": list(self.chains[self.chain_index]),
            "chain_index": self.chain_index,
        }

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Resets the scene (init state as in :class:`SuiteEnv`) and starts the chain's first subtask."""
        if options and "chain" in options:
            self.chain_index = self._check_chain(options["chain"])
        self.subtask_index = 0
        return super().reset(seed=seed, options=options)

    def on_reset(self) -> None:
        self.sim_env.sim.model.geom_rgba[self._bulb] = LIGHT_OFF

    def evaluate(self) -> bool:
        """Advances past every subtask the oracle accepts; True once the whole chain is done."""
        self.completed_now = 0
        if self.subtask_index < CHAIN_LENGTH and super().evaluate():
            self.subtask_index += 1
            self.completed_now = 1
            self.steps = 0  # the next subtask gets its own budget
            self.start = P.snapshot(self.sim_env, self.latches)
        return self.subtask_index >= CHAIN_LENGTH

    def step(self, action: np.ndarray) -> tuple[dict[str, np.ndarray], SupportsFloat, bool, bool, dict[str, Any]]:
        """One step; reward 1 when a subtask completes; terminates after the fifth."""
        obs, _, terminated, truncated, info = super().step(action)
        self.sim_env.sim.model.geom_rgba[self._bulb] = LIGHT_ON if self.latches.light else LIGHT_OFF
        return obs, float(self.completed_now), terminated, truncated, info


def main(argv: list[str] | None = None) -> int:
    """``--generate`` rewrites ``suites/chains.json`` from the fixed seed."""
    ap = argparse.ArgumentParser(description="CALVIN-like chains")
    ap.add_argument("--generate", action="store_true")
    args = ap.parse_args(argv)
    if args.generate:
        suite = load_suite(CHAIN_SUITE)
        chains = generate_chains(suite)
        doc = {"seed": CHAIN_SEED, "length": CHAIN_LENGTH, "subtasks": [t.name for t in suite.tasks], "chains": chains}
        (suites_dir() / "chains.json").write_text(json.dumps(doc, indent=0) + "\n")
        print(f"wrote {len(chains)} chains")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
