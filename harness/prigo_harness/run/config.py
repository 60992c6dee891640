"""Benchmark run configuration: profiles from ``suites/profiles.toml``, CLI overrides,
validation, the config hash and the episode keys.

An episode key is (suite, task, init_state, seed, policy, arm, taxonomy, chain); a PG
episode and its no-PG twin differ only in arm (and taxonomy), share init state, env
seed and initial noise, and so pair exactly (common random numbers).

Example:
    >>> from prigo_harness.run.config import resolve, episodes
    >>> cfg = resolve("quick", {"suites": ["libero_goal"], "init_states": 1, "policies": ["fp"]})
    >>> len(episodes(cfg))   # 10 tasks x 1 init state x 1 policy x 2 arms
    20
"""

from __future__ import annotations

import hashlib
import json
import tomllib
import zlib
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Dict, List, Optional

from ..envs import CHAIN_SUITE, LIBERO_SUITES
from ..envs.spec import load_suite, suites_dir
from ..errors import ConfigError

POLICIES = ("dp", "fp")
ARMS = ("nopg", "pg")
ABLATION_TAXONOMIES = ("no_push_pull", "no_hybrid")
#: Keys that change how a run executes, not what it measures: not hashed.
RUNTIME_KEYS = ("workers",)
#: Physics stepping of the envs (``prigo_harness.envs.native_stepping``); hashed, since
#: the two differ by floating-point rounding.
STEPPINGS = ("native", "robosuite")
GUIDANCE_KEYS = ("eta", "eta_schedule", "temperature", "scores", "window", "repeats", "clip_grad_norm", "normalize_grad")


def profiles_path() -> Path:
    return suites_dir() / "profiles.toml"


def load_profiles() -> Dict[str, Any]:
    with open(profiles_path(), "rb") as f:
        return tomllib.load(f)


def resolve(profile: str, overrides: Optional[Dict[str, Any]] = None) -> Dict[str, Any]:
    """The profile's settings with `overrides` (None values ignored), validated."""
    raw = load_profiles()
    profiles = raw.get("profiles", {})
    if profile not in profiles:
        raise ConfigError(f"unknown profile {profile!r}; valid: {', '.join(profiles)}")
    cfg = dict(profiles[profile])
    cfg["profile"] = profile
    cfg["guidance"] = dict(cfg.get("guidance", raw.get("guidance", {})))
    cfg.setdefault("stepping", "native")
    for k, v in (overrides or {}).items():
        if k == "guidance" and v is not None:
            cfg["guidance"].update(v)  # single settings on top of the profile's
        elif v is not None:
            cfg[k] = v
    validate(cfg)
    return cfg


def _names(cfg: Dict[str, Any], key: str, valid: tuple) -> None:
    bad = [v for v in cfg[key] if v not in valid]
    if bad or not cfg[key]:
        raise ConfigError(f"unknown {key} {bad or cfg[key]!r}; valid: {', '.join(valid)}")


def validate(cfg: Dict[str, Any]) -> None:
    for key in ("suites", "policies", "arms", "seeds", "tasks", "init_states", "chains", "n_action_steps", "workers", "stepping"):
        if key not in cfg:
            raise ConfigError(f"config lacks {key!r}")
    _names(cfg, "suites", (*LIBERO_SUITES, CHAIN_SUITE))
    _names(cfg, "policies", POLICIES)
    if cfg["stepping"] not in STEPPINGS:
        raise ConfigError(f"unknown stepping {cfg['stepping']!r}; valid: {', '.join(STEPPINGS)}")
    _names(cfg, "arms", ARMS)
    for key in ("init_states", "chains", "workers", "n_action_steps"):
        if not isinstance(cfg[key], int) or cfg[key] < (0 if key == "chains" else 1):
            raise ConfigError(f"{key} must be an integer >= {0 if key == 'chains' else 1}, got {cfg[key]!r}")
    if not all(isinstance(s, int) and s >= 0 for s in cfg["seeds"]) or not cfg["seeds"]:
        raise ConfigError(f"seeds must be non-negative integers, got {cfg['seeds']!r}")
    sb = cfg.get("step_budget")
    if sb is not None and (not isinstance(sb, int) or sb < 1):
        raise ConfigError(f"step_budget must be a positive integer, got {sb!r}")
    if cfg["tasks"] != "all" and not (isinstance(cfg["tasks"], list) and all(isinstance(t, int) for t in cfg["tasks"])):
        raise ConfigError(f"tasks must be 'all' or a list of task indices, got {cfg['tasks']!r}")
    unknown = set(cfg["guidance"]) - set(GUIDANCE_KEYS)
    if unknown:
        raise ConfigError(f"unknown guidance keys {sorted(unknown)}; valid: {', '.join(GUIDANCE_KEYS)}")
    for suite in cfg["suites"]:
        if suite == CHAIN_SUITE:
            continue
        spec = load_suite(suite)
        if cfg["init_states"] > spec.num_init_states:
            raise ConfigError(f"{suite} has {spec.num_init_states} init states, asked for {cfg['init_states']}")
        if cfg["tasks"] != "all":
            bad = [t for t in cfg["tasks"] if not 0 <= t < len(spec.tasks)]
            if bad:
                raise ConfigError(f"{suite} has tasks 0..{len(spec.tasks) - 1}, asked for {bad}")


def config_hash(cfg: Dict[str, Any]) -> str:
    """sha256 of the canonical JSON of what the run measures (16 hex digits)."""
    measured = {k: v for k, v in cfg.items() if k not in RUNTIME_KEYS}
    return hashlib.sha256(json.dumps(measured, sort_keys=True).encode()).hexdigest()[:16]


@dataclass(frozen=True, order=True)
class EpisodeKey:
    suite: str
    task: int
    init_state: int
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

    @staticmethod
    def of(record: Dict[str, Any]) -> "EpisodeKey":
        return EpisodeKey(
            record["suite"], record["task"], record["init_state"], record["seed"], record["policy"],
            record["arm"], record["taxonomy"], record.get("chain"),
        )


def arms_of(cfg: Dict[str, Any]) -> List[tuple]:
    """(arm, taxonomy) pairs: no-PG, PG with the full taxonomy, and with --ablation PG
    with each ablated taxonomy."""
    out = [(a, "full") for a in cfg["arms"]]
    if cfg.get("ablation") and "pg" in cfg["arms"]:
        out += [("pg", t) for t in ABLATION_TAXONOMIES]
    return out


def episodes(cfg: Dict[str, Any]) -> List[EpisodeKey]:
    """Every episode of the run, in a fixed order (paired arms adjacent)."""
    keys = []
    for suite in cfg["suites"]:
        if suite == CHAIN_SUITE:
            units = [(0, 0, c) for c in range(cfg["chains"])]
        else:
            n = len(load_suite(suite).tasks)
            tasks = range(n) if cfg["tasks"] == "all" else cfg["tasks"]
            units = [(t, i, None) for t in tasks for i in range(cfg["init_states"])]
        for task, init, chain in units:
            for seed in cfg["seeds"]:
                for policy in cfg["policies"]:
                    for arm, tax in arms_of(cfg):
                        keys.append(EpisodeKey(suite, task, init, seed, policy, arm, tax, chain))
    return keys
