"""The one way the harness builds a chunk policy: :func:`make_policy`.

A policy of a run is named: a reference one (``dp``, ``fp``: a shipped or ``--checkpoints``
checkpoint of the suite, sampled natively) or one a run addresses (``NAME=lerobot:DIR``,
``ws://HOST:PORT``, ``lerobot-server:DIR``: :mod:`.external`). The runner's workers, its
preflight, the benchmarks, the expert report, DAgger and the learning curves all build
theirs here, so the sampler a reference DP uses (DDPM-10 unless a run says DDIM-10 or
DDPM-100: ``vocabulary.DP_SAMPLERS``) is decided in one place.

Example:
    >>> from prigo_harness.policies.factory import make_policy
    >>> p = make_policy("libero_goal", "dp")
    >>> type(p).__name__, p.sampler, p.steps, p.horizon, p.action_dim
    ('NativeChunkPolicy', 'ddpm', 10, 16, 7)
    >>> q = make_policy("libero_goal", "dp", dp_sampler="ddim")
    >>> q.sampler, q.steps
    ('ddim', 10)
"""

from __future__ import annotations

from typing import Any, Mapping, Optional, Tuple

from ..vocabulary import DEFAULT_DP_SAMPLER, dp_sampler_steps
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
    model = checkpoints.load_policy(suite, name, root=root)
    return NativeChunkPolicy(model, *dp_sampler_steps(dp_sampler)) if name == "dp" else NativeChunkPolicy(model)


def sampler_for(kind: str, sampler: Optional[str] = None, steps: Optional[int] = None) -> Tuple[Optional[str], Optional[int]]:
    """The (sampler, steps) a reference policy of ``kind`` is sampled with: the ones asked
    for, else what a run uses: a diffusion policy the reference DP's
    (``vocabulary.DEFAULT_DP_SAMPLER``: DDPM-10), a flow policy its core default (None,
    None: Euler-10)."""
    if sampler is not None or steps is not None:
        return sampler, steps
    return dp_sampler_steps(DEFAULT_DP_SAMPLER) if kind == "diffusion" else (None, None)


def policy_from_checkpoint(path: PathLike, sampler: Optional[str] = None, steps: Optional[int] = None) -> NativeChunkPolicy:
    """The native policy of one checkpoint file (a snapshot, a DAgger round's training),
    sampled as a run samples it (:func:`sampler_for`) unless told otherwise, so that what
    selects and what DAgger rolls out is what the tables evaluate."""
    model = checkpoints.load_policy(path)
    return NativeChunkPolicy(model, *sampler_for(model.kind, sampler, steps))


__all__ = ["make_policy", "policy_from_checkpoint", "sampler_for"]
