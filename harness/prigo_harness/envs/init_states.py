"""Fixed initial states per task, derived exactly from seeds (LIBERO ships 50 per task).

State ``i`` of task ``t`` in suite ``s`` comes from ``numpy.random.default_rng([s.seed, t,
variant, i])`` (PCG64, identical on every machine for the pinned numpy): each free object
is placed uniformly in its region with a uniform heading, rejecting overlaps. The
``shifted`` variant samples in a ring *outside* the nominal region (grown by
``region_grow``), i.e. beyond the demonstrations' range.

Example:
    >>> from prigo_harness.envs.init_states import check_variant
    >>> check_variant("nominal"), check_variant("shifted")  # the variant's seed component
    (0, 1)
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np

from ..errors import ConfigError
from ..vocabulary import VARIANTS
from .spec import ObjectSpec

MAX_TRIES = 2000
CLEARANCE = 0.012  # gap between footprints (m) so no two objects start in contact


@dataclass(frozen=True)
class Footprint:
    """What placement needs to know of a built object: footprint radius and origin height."""

    radius: float
    origin_z: float  # origin height above the table top when resting


@dataclass(frozen=True)
class InitState:
    """An initial configuration: free-object poses (pos xyz + quat wxyz) and fixture joints."""

    poses: Mapping[str, np.ndarray]
    joints: Mapping[str, float]


def _region(o: ObjectSpec) -> tuple[float, float, float, float]:
    if o.region is None:
        raise ConfigError(f"free object {o.name!r} has no placement region")
    return o.region


def sample_init_state(
    objects: Sequence[ObjectSpec],
    footprints: Mapping[str, Footprint],
    table_top: np.ndarray,
    seed: Sequence[int],
    grow: float = 0.0,
) -> InitState:
    """Samples one initial state from the integer seed sequence ``seed``.

    Args:
        objects: the scene's objects; those with a region are free and get placed.
        footprints: per free object, its footprint radius and resting origin height.
        table_top: world position of the table-top centre.
        seed: entropy for :func:`numpy.random.default_rng`.
        grow: if positive, sample outside the nominal region and inside it grown by ``grow``.
    """
    rng = np.random.default_rng(list(seed))
    placed: list[tuple[np.ndarray, float]] = []
    poses: dict[str, np.ndarray] = {}
    for o in objects:
        if o.name not in footprints:
            continue
        x0, x1, y0, y1 = _region(o)
        fp = footprints[o.name]
        for _ in range(MAX_TRIES):
            xy = rng.uniform([x0 - grow, y0 - grow], [x1 + grow, y1 + grow])
            inside = x0 <= xy[0] <= x1 and y0 <= xy[1] <= y1
            if grow > 0 and inside:
                continue
            if all(np.linalg.norm(xy - p) > fp.radius + r + CLEARANCE for p, r in placed):
                break
        else:
            raise ConfigError(f"could not place {o.name!r} without overlap in {MAX_TRIES} tries; widen its region")
        yaw = rng.uniform(*o.yaw) if o.yaw[1] > o.yaw[0] else o.yaw[0]
        placed.append((xy, fp.radius))
        pos = table_top + np.array([xy[0], xy[1], fp.origin_z])
        poses[o.name] = np.concatenate([pos, [np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)]])
    joints = {o.name: o.joint for o in objects if o.name not in footprints}
    return InitState(poses=poses, joints=joints)


def check_index(index: int, count: int) -> int:
    """Validates an init-state index; out of range raises :class:`ConfigError` with the range."""
    if isinstance(index, bool) or not isinstance(index, (int, np.integer)) or not 0 <= int(index) < count:
        raise ConfigError(f"init_state must be an integer in [0, {count}), got {index!r}")
    return int(index)


def check_variant(variant: str) -> int:
    """The numeric id of a variant name (part of the seed); unknown names raise :class:`ConfigError`."""
    if variant not in VARIANTS:
        raise ConfigError(f"unknown variant {variant!r}; valid variants: {list(VARIANTS)}")
    return VARIANTS.index(variant)
