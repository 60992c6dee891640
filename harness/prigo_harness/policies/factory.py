"""The one way the harness builds a chunk policy: :func:`make_policy`.

A policy of a run is named: a reference one (``dp``, ``fp``: a shipped or ``--checkpoints``
checkpoint of the suite, sampled natively) or one a run addresses (``NAME=lerobot:DIR``,
``ws://HOST:PORT``, ``lerobot-server:DIR``: :mod:`.external`). The runner's workers, its
preflight, the benchmarks, the expert report, DAgger and the learning curves all build
theirs here, so the sampler a reference DP uses (DDIM-10 unless a run says DDPM-100) is
decided in one place.

Example:
    >>> from prigo_harness.policies.factory import make_policy
    >>> p = make_policy("libero_goal", "dp")
    >>> type(p).__name__, p.sampler, p.horizon, p.action_dim
    ('NativeChunkPolicy', 'ddim', 16, 7)
    >>> make_policy("libero_goal", "dp", dp_sampler="ddpm").sampler
    'ddpm'
"""

from __future__ import annotations

from typing import Any, Mapping, Optional

from ..vocabulary import DEFAULT_DP_SAMPLER
from . import checkpoints
from .checkpoints import PathLike
from .native import NativeChunkPolicy


def make_policy(suite: str, name: str, *, servers: Optional[Mapping[str, str]] = None, root: Optional[PathLike] = None,
                dp_sampler: str = DEFAULT_DP_SAMPLER) -> Any:
    """``name``'s chunk policy on ``suite``: the address ``servers`` gives it (opened now:
    in-process LeRobot, a connection to a server), else the reference checkpoint of
    ``(suite, name)`` under ``root`` (default: the shipped ones), the DP sampled by
    ``dp_sampler``. Bad names and files raise ConfigError / CheckpointError."""
    address = (servers or {}).get(name)
    if address is not None:
        from .external import open_policy

        return open_policy(address)
    return NativeChunkPolicy(checkpoints.load_policy(suite, name, root=root), dp_sampler if name == "dp" else None)


def policy_from_checkpoint(path: PathLike, sampler: Optional[str] = None, steps: Optional[int] = None) -> NativeChunkPolicy:
    """The native policy of one checkpoint file (a snapshot, a DAgger round's training),
    sampled by its kind's default (DDIM-10, Euler-10) unless told otherwise."""
    return NativeChunkPolicy(checkpoints.load_policy(path), sampler, steps)


__all__ = ["make_policy", "policy_from_checkpoint"]
