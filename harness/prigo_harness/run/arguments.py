"""The command line of ``python -m prigo_harness run``, turned into the typed config.

Flags only name :class:`~prigo_harness.run.config.RunConfig` /
:class:`~prigo_harness.run.config.Runtime` fields; the values are coerced and validated
by the config itself, so ``--guidance eta=abc`` and ``--episodes -1`` exit 2 with a
message like every other bad value.

Example:
    >>> from prigo_harness.run.arguments import parse
    >>> cfg, rt, opts = parse(["--suites", "libero_goal", "--episodes", "2", "--guidance", "eta=0.5"])
    >>> cfg.n_init_states, cfg.n_chains, cfg.guidance.eta, rt.workers, opts.resume
    (2, 2, 0.5, 2, False)
"""

from __future__ import annotations

import argparse
import dataclasses
from typing import Any, Dict, List, Optional, Tuple

from ..cli import command_parser
from ..errors import ConfigError
from ..vocabulary import ARMS, EXECUTORS
from .config import RunConfig, Runtime, build, load

USAGE = """python -m prigo_harness run [--profile quick|full|nightly] [--suites ...] [--policies dp,fp]
    [--arms nopg,pg,oracle,placebo] [--ablation] [--episodes N | --init-states N --chains N] [--workers N]
    [--out DIR] [--resume] [--reuse RUN ...] [--seed S] [--guidance KEY=VALUE ...] [--guidance-profile FILE] [--primary COMPARISON ...]
    [--cameras agentview,wrist] [--image-size N]
    [--executor serial|process|ray] [--video N]"""


def _default(config: type, name: str) -> str:
    """``default: VALUE`` of a config field, read from the config class, so no help text
    restates a default the config owns (the flags' own argparse default is None: unset)."""
    f = {f.name: f for f in dataclasses.fields(config)}[name]
    value = f.default if f.default is not dataclasses.MISSING else f.default_factory()  # type: ignore[misc]
    if isinstance(value, tuple):
        value = ",".join(map(str, value))
    return f"default: {value}"


def parser() -> argparse.ArgumentParser:
    p = command_parser("run", "The paired PG / no-PG benchmark (default: --profile quick).", usage=USAGE)
    p.add_argument("--profile", default="quick", help="profile in suites/profiles.toml (quick, full, nightly)")
    p.add_argument("--suites", help="comma-separated suites (default: the profile's)")
    p.add_argument("--policies", help="comma-separated: dp, fp")
    p.add_argument("--arms", help=f"comma-separated: {', '.join(ARMS)} ({_default(RunConfig, 'arms')})")
    p.add_argument("--ablation", action="store_true", default=None, help="add PG with the no_push_pull and no_hybrid taxonomies")
    p.add_argument("--episodes", help="shorthand: init states per task and chains per arm")
    p.add_argument("--init-states", dest="n_init_states", help="init states per task (indices 0..N-1)")
    p.add_argument("--first-init-state", dest="first_init_state",
                   help=f"first init-state index ({_default(RunConfig, 'first_init_state')}; 50..59 are the calibration states)")
    p.add_argument("--chains", dest="n_chains", help="chains per arm")
    p.add_argument("--dp-sampler", dest="dp_sampler", help=f"the reference DP's sampler: ddpm10 (DDPM on 10 timesteps), ddim (DDIM-10) or ddpm (DDPM-100) ({_default(RunConfig, 'dp_sampler')})")
    p.add_argument("--variant", help=f"scene variant: nominal or shifted (the distribution shift) ({_default(RunConfig, 'variant')})")
    p.add_argument("--tasks", help="comma-separated task indices (default: all)")
    p.add_argument("--step-budget", help="override every suite's step budget (smoke runs)")
    p.add_argument("--stepping", help=f"native (the control step in the Rust core) or robosuite (its Python controller) ({_default(RunConfig, 'stepping')})")
    p.add_argument("--n-action-steps", help=f"actions executed per chunk ({_default(RunConfig, 'n_action_steps')})")
    p.add_argument("--guidance", action="append", metavar="KEY=VALUE",
                   help="one guidance setting over the profile's, e.g. eta=0.5 (repeatable; fields of GuidanceSettings)")
    p.add_argument("--guidance-profile", dest="guidance_profile", metavar="FILE",
                   help="per-policy guidance ([guidance.POLICY] tables, e.g. written by calibrate); --guidance still wins")
    p.add_argument("--oracle-flip", dest="oracle_flip", help=f"oracle arm: probability per position of a wrong target class ({_default(RunConfig, 'oracle_flip')})")
    p.add_argument("--oracle-smoothing", dest="oracle_smoothing", help=f"oracle and placebo arms: epsilon of the one-hot target ({_default(RunConfig, 'oracle_smoothing')})")
    p.add_argument("--cameras", help="comma-separated cameras rendered into the observations: agentview, wrist "
                                     "(LeRobot's LIBERO image convention; default none: state only)")
    p.add_argument("--image-size", dest="image_size", help=f"camera image height and width, pixels ({_default(RunConfig, 'image_size')})")
    p.add_argument("--primary", action="append", metavar="COMPARISON",
                   help="a table's primary comparison, named before the run, e.g. 'fp pg vs nopg on average' "
                        "(repeatable; default: that and 'fp pg vs nopg on chains'); the other tests are Holm-adjusted")
    p.add_argument("--seed", help="run seed (replaces the profile's seeds)")
    p.add_argument("--workers", help=f"worker processes ({_default(Runtime, 'workers')})")
    p.add_argument("--executor", choices=EXECUTORS, help=f"where episodes run ({_default(Runtime, 'executor')})")
    p.add_argument("--address", help="Ray cluster to run on, HOST:PORT of its head (--executor ray; default: a local instance)")
    p.add_argument("--connect-timeout", dest="connect_timeout_s", help=f"seconds to wait for the Ray cluster to answer ({_default(Runtime, 'connect_timeout_s')})")
    p.add_argument("--checkpoints", help="checkpoint folder (default: the shipped ones)")
    p.add_argument("--out", help="run folder (default runs/<profile>-<time>; nightly: results/nightly/<date>)")
    p.add_argument("--resume", action="store_true", help="continue the run in --out")
    p.add_argument("--reuse", action="append", metavar="RUN", default=[],
                   help="take the episodes this run folder recorded under what reaches their arm (run/reuse.py) "
                        "instead of running them again (repeatable; the first folder holding a key gives it)")
    p.add_argument("--allow-training-states", dest="allow_training_states", action="store_true", default=None,
                   help="run even where a checkpoint learned from an evaluated init state (the manifest names the overlap)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--video", help=f"after the run, render the first N pairs of each cell as side-by-side videos ({_default(Runtime, 'video')})")
    p.add_argument("--warn-loss-rises", dest="warn_loss_rises",
                   help=f"warn when more than this fraction of a cell's guided updates raised the loss ({_default(Runtime, 'warn_loss_rises')})")
    p.add_argument("--verbose", action="store_true", help="print the whole config and every robosuite log line")
    return p


def guidance_settings(pairs: Optional[List[str]]) -> Dict[str, str]:
    out = {}
    for kv in pairs or []:
        key, sep, value = kv.partition("=")
        if not sep or not key:
            raise ConfigError(f"--guidance expects KEY=VALUE, got {kv!r}")
        out[key.strip()] = value.strip()
    return out


def parse(argv: Optional[List[str]]) -> Tuple[RunConfig, Runtime, argparse.Namespace]:
    """(config, runtime, the remaining options: out, resume, reuse, no_progress, verbose)."""
    a = parser().parse_args(argv)
    chains = a.n_chains if a.n_chains is not None else a.episodes
    overrides: Dict[str, Any] = {
        "suites": a.suites, "policies": a.policies, "arms": a.arms, "ablation": a.ablation, "tasks": a.tasks,
        "n_init_states": a.n_init_states if a.n_init_states is not None else a.episodes, "n_chains": chains,
        "first_init_state": a.first_init_state, "dp_sampler": a.dp_sampler, "variant": a.variant,
        "step_budget": a.step_budget, "stepping": a.stepping, "n_action_steps": a.n_action_steps,
        "seeds": None if a.seed is None else [a.seed],
        "oracle_flip": a.oracle_flip, "oracle_smoothing": a.oracle_smoothing, "primary": a.primary,
        "cameras": a.cameras, "image_size": a.image_size,
    }
    cfg = load(a.profile, guidance=guidance_settings(a.guidance), guidance_profile=a.guidance_profile, **overrides)
    rt_values = {k: getattr(a, k) for k in ("workers", "executor", "address", "connect_timeout_s", "checkpoints", "video", "warn_loss_rises", "allow_training_states")}
    rt = build(Runtime, {k: v for k, v in rt_values.items() if v is not None}, "")
    if rt.video and ("nopg" not in cfg.arms or not cfg.taxonomies):
        raise ConfigError("--video films pairs: the arms must include nopg and a guided arm (pg, oracle or placebo)")
    return cfg, rt, a
