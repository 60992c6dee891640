"""The episodes of a run and their keys.

An episode key is (suite, task, init_state, seed, policy, arm, taxonomy, chain); a PG
episode and its no-PG twin differ only in arm (and taxonomy), share init state, env
seed and initial noise, and so pair exactly (common random numbers).

Example:
    >>> from prigo_harness.run.config import load
    >>> from prigo_harness.run.episodes import episode_keys
    >>> keys = episode_keys(load("quick", suites=("libero_goal",), policies=("fp",)))
    >>> len(keys), keys[0].arm, keys[1].arm, keys[0].env_seed == keys[1].env_seed
    (20, 'nopg', 'pg', True)
    >>> keys[1].slug(), EpisodeKey.parse(keys[1].slug()) == keys[1]
    ('libero_goal-t0-i0-s0-fp-pg-full', True)
"""

from __future__ import annotations

import re
import zlib
from dataclasses import asdict, dataclass
from typing import Any, Dict, List, Optional

from ..envs.spec import load_suite
from ..errors import ConfigError
from ..suite_kinds import kind_of
from .config import RunConfig

#: How :attr:`EpisodeKey.env_seed` is derived (written into the manifest's protocol).
ENV_SEED_RULE = "crc32(suite/task/init_state/chain) xor seed * 0x9E3779B1"
#: A key as text (file names, ``replay --episode``): suite-t<task>-i<init>[-c<chain>]-s<seed>-policy-arm-taxonomy;
#: no name of a suite, policy, arm or taxonomy holds a ``-``.
_SLUG = re.compile(r"^(?P<suite>[a-z0-9_]+)-t(?P<task>\d+)-i(?P<init>\d+)(?:-c(?P<chain>\d+))?-s(?P<seed>\d+)"
                   r"-(?P<policy>[a-z0-9_]+)-(?P<arm>[a-z0-9_]+)-(?P<taxonomy>[a-z0-9_]+)$")


@dataclass(frozen=True, order=True)
class EpisodeKey:
    suite: str
    task: int
    init_state: int
    """The init-state index (0 for chains)."""
    seed: int
    policy: str
    arm: str
    taxonomy: str
    chain: Optional[int] = None

    def as_dict(self) -> Dict[str, Any]:
        return asdict(self)

    @property
    def env_seed(self) -> int:
        """The env and noise seed: the run seed mixed with the episode's identity (not
        its arm), so twins share it and different tasks and init states do not."""
        ident = f"{self.suite}/{self.task}/{self.init_state}/{self.chain}"
        return (zlib.crc32(ident.encode()) ^ (self.seed * 0x9E3779B1)) & 0x7FFFFFFF

    def slug(self) -> str:
        """The key as one file-name-safe word; :meth:`parse` reads it back."""
        chain = "" if self.chain is None else f"-c{self.chain}"
        return (f"{self.suite}-t{self.task}-i{self.init_state}{chain}-s{self.seed}"
                f"-{self.policy}-{self.arm}-{self.taxonomy}")

    @staticmethod
    def parse(text: str) -> "EpisodeKey":
        """The key of a :meth:`slug`, e.g. ``libero_goal-t0-i1-s0-fp-pg-full``; else a ConfigError."""
        m = _SLUG.match(text.strip())
        if m is None:
            raise ConfigError(f"not an episode key: {text!r} (expected e.g. libero_goal-t0-i1-s0-fp-pg-full, "
                              "chains-t0-i0-c3-s0-dp-nopg-full)")
        chain = None if m["chain"] is None else int(m["chain"])
        return EpisodeKey(m["suite"], int(m["task"]), int(m["init"]), int(m["seed"]), m["policy"], m["arm"], m["taxonomy"], chain)

    @staticmethod
    def of(record: Dict[str, Any]) -> "EpisodeKey":
        return EpisodeKey(
            record["suite"], record["task"], record["init_state"], record["seed"], record["policy"],
            record["arm"], record["taxonomy"], record.get("chain"),
        )


def episode_keys(cfg: RunConfig) -> List[EpisodeKey]:
    """Every episode of the run, in a fixed order (paired arms adjacent)."""
    keys = []
    for suite in cfg.suites:
        if kind_of(suite).chained:
            units = [(0, 0, c) for c in range(cfg.n_chains)]
        else:
            n = len(load_suite(suite).tasks)
            tasks = range(n) if cfg.tasks == "all" else cfg.tasks
            units = [(t, i, None) for t in tasks for i in cfg.init_states]
        for task, init, chain in units:
            for seed in cfg.seeds:
                for policy in cfg.policies:
                    for arm, tax in cfg.arm_pairs():
                        keys.append(EpisodeKey(suite, task, init, seed, policy, arm, tax, chain))
    return keys
