"""Suite kinds: what every suite of one kind shares, in one place.

A suite is LIBERO-style (one robosuite scene per task, episodes bound to a task and an
init state), the CALVIN-like chains (episodes bound to a chain of five subtasks, scored
by how many they complete in a row) or Meta-World (Meta-World's own envs, 4-D actions
without rotation). Code that needs to know which asks :func:`kind_of` for the suite's
:class:`SuiteKind` and reads what it needs (its env class, its oracle, its action
layout, what an episode is bound to, what its record scores) instead of comparing
suite names. Adding a kind is adding one entry to :data:`KINDS` and the modules it
names. Entry points are ``module:attribute`` strings, loaded only when used, so this
module imports nothing heavy.

Example:
    >>> from prigo_harness.suite_kinds import kind_of
    >>> k = kind_of("chains")
    >>> k.name, k.episode_key, k.outcome, k.step_budget_unit, k.layout
    ('chains', 'chain', 'completed', 'per subtask', 'libero')
    >>> m = kind_of("metaworld_mt10")
    >>> m.layout, m.variants, m.dagger, m.chained
    ('metaworld', ('nominal',), '', False)
    >>> kind_of("libero_90")
    Traceback (most recent call last):
    ...
    prigo_harness.errors.ConfigError: unknown suite 'libero_90'; valid suites: libero_spatial, libero_object, libero_goal, libero_long, chains, metaworld_mt10, metaworld_mt50
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import Any, Tuple

from .errors import ConfigError


@dataclass(frozen=True)
class SuiteKind:
    """What the suites of one kind share."""

    name: str
    """``libero``, ``chains`` or ``metaworld``."""
    suites: Tuple[str, ...]
    """Its suites (``suites/<name>.toml``)."""
    env: str
    """The Gymnasium entry point of its envs (``module:Class``)."""
    episode_key: str
    """What one episode is bound to besides its init state: ``task`` or ``chain``."""
    outcome: str
    """The record field that scores an episode: ``success`` (bool) or ``completed``
    (subtasks done in a row)."""
    layout: str
    """The core's action-layout preset of its actions (``ActionLayout.preset``)."""
    variants: Tuple[str, ...]
    """The scene variants it has (``nominal``; LIBERO-style and chains also ``shifted``)."""
    oracle: str
    """The oracle arm's look-ahead predictor (``module:Class``)."""
    expert: str
    """Its scripted expert (``module:Class``, built from an env, ``act(obs)``): what
    demos, DAgger labels and the reports' expert column run."""
    demos: str
    """Its demos writer, ``module:function`` taking the parsed ``demos`` arguments."""
    dagger: str
    """Its DAgger round, ``module:function`` taking the parsed ``dagger`` arguments
    (``training/dagger.py`` parses them; episodes per task, chains: per subtask, from fresh
    training states), or '' where no DAgger runs."""
    step_budget_unit: str
    """What a step budget bounds: ``per episode`` or ``per subtask``."""
    cameras: Tuple[str, ...]
    """The cameras its envs can render into observations (``envs/cameras.py``)."""
    tables: str = ""
    """Its own tables beside the core's (``module:function`` taking a run's records and
    its ``tables/`` folder, returning a Markdown section), or '' for none."""

    @property
    def chained(self) -> bool:
        """Whether its episodes are chains (no task index; ``completed`` scores them)."""
        return self.episode_key == "chain"

    def load(self, entry_point: str) -> Any:
        """The attribute a ``module:attribute`` entry point of this kind names, imported now."""
        module, _, attr = entry_point.partition(":")
        return getattr(importlib.import_module(module), attr)


LIBERO = SuiteKind(
    name="libero",
    suites=("libero_spatial", "libero_object", "libero_goal", "libero_long"),
    env="prigo_harness.envs.gym_env:SuiteEnv",
    episode_key="task",
    outcome="success",
    layout="libero",
    variants=("nominal", "shifted"),
    oracle="prigo_harness.policies.oracle:OraclePredictor",
    expert="prigo_harness.envs.experts:Expert",
    demos="prigo_harness.kinds.libero.demos:suite_main",
    dagger="prigo_harness.training.dagger:tasks_main",
    step_budget_unit="per episode",
    cameras=("agentview", "wrist"),
)
CHAINS = SuiteKind(
    name="chains",
    suites=("chains",),
    env="prigo_harness.kinds.chains.env:ChainEnv",
    episode_key="chain",
    outcome="completed",
    layout="libero",
    variants=("nominal", "shifted"),
    oracle="prigo_harness.policies.oracle:OraclePredictor",
    expert="prigo_harness.envs.experts:Expert",
    demos="prigo_harness.kinds.chains.demos:chains_main",
    dagger="prigo_harness.kinds.chains.dagger:chains_dagger_main",
    step_budget_unit="per subtask",
    cameras=("agentview", "wrist"),
    tables="prigo_harness.kinds.chains.subtasks:write",
)
METAWORLD = SuiteKind(
    name="metaworld",
    suites=("metaworld_mt10", "metaworld_mt50"),
    env="prigo_harness.kinds.metaworld.env:MetaWorldEnv",
    episode_key="task",
    outcome="success",
    layout="metaworld",
    variants=("nominal",),
    oracle="prigo_harness.kinds.metaworld.oracle:MetaWorldOraclePredictor",
    expert="prigo_harness.kinds.metaworld.expert:MetaWorldExpert",
    demos="prigo_harness.kinds.metaworld.demos:metaworld_main",
    dagger="",
    step_budget_unit="per episode",
    cameras=(),
)
#: Every kind, in the order their suites are listed.
KINDS: Tuple[SuiteKind, ...] = (LIBERO, CHAINS, METAWORLD)
_BY_SUITE = {s: k for k in KINDS for s in k.suites}


def kind_of(suite: str) -> SuiteKind:
    """The kind of ``suite``; a ConfigError naming the valid suites for any other name."""
    try:
        return _BY_SUITE[suite]
    except KeyError:
        raise ConfigError(f"unknown suite {suite!r}; valid suites: {', '.join(_BY_SUITE)}") from None


__all__ = ["SuiteKind", "LIBERO", "CHAINS", "METAWORLD", "KINDS", "kind_of"]
