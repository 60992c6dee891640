"""Suite definitions as data: the TOML files under ``suites/`` parsed into frozen specs.

A suite file has a catalogue ``[objects.<name>]`` (kind, colour, placement region or
fixed position, initial joint value), a default scene (``scene = [names]``), a
``[shifted]`` table for the distribution-shift variant, and ``[[tasks]]`` (name,
instruction, optional scene/regions/joint overrides, success predicates, expert plan).
Positions are metres relative to the table-top centre; +x points away from the robot,
+y to its left.

Example:
    >>> from prigo_harness.envs.spec import load_suite
    >>> s = load_suite("libero_goal")
    >>> s.step_budget, len(s.tasks)
    (300, 10)
"""

from __future__ import annotations

import os
import tomllib
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ConfigError
from .objects import kind

SUITES_ENV = "PRIGO_SUITES_DIR"
#: Calibration init states per task of a robosuite suite (its TOML may say
#: ``calibration_init_states``): indices 50-59 beside LIBERO's 50 evaluation states.
CALIBRATION_INIT_STATES = 10
#: Training init states (demos, DAgger rollouts) start here, drawn by the same seeded rule
#: as the others, far from the evaluation (0-49) and calibration (50-59) ones: nothing a
#: table reports or calibration tunes on is a state a network learned from.
TRAINING_INIT_START = 1000
#: Training init states between two DAgger rounds' first states (round r starts at
#: TRAINING_INIT_START + r * DAGGER_ROUND_STRIDE; the scripted demos use the first ones).
DAGGER_ROUND_STRIDE = 10_000
#: The policies' DAgger rounds stop below this one; its training init states (from
#: TRAINING_INIT_START + PANET_DAGGER_ROUND * DAGGER_ROUND_STRIDE) are PANet's DAgger's
#: (``panet-dagger``), so no PANet state is a policy's DAgger state.
PANET_DAGGER_ROUND = 8
#: How many training init states a task has (indices TRAINING_INIT_START ..).
TRAINING_INIT_STATES = 100_000


def suites_dir() -> Path:
    """Where the suite files live: ``$PRIGO_SUITES_DIR`` or the repository's ``suites/``."""
    env = os.environ.get(SUITES_ENV)
    path = Path(env) if env else Path(__file__).resolve().parents[3] / "suites"
    if not path.is_dir():
        raise ConfigError(f"suite directory {path} not found; set {SUITES_ENV} to the repository's suites/")
    return path


@dataclass(frozen=True)
class ObjectSpec:
    """One catalogue entry: a free object with a placement region, or a fixed fixture."""

    name: str
    kind: str
    color: str | None = None
    size: tuple[float, ...] | None = None
    region: tuple[float, float, float, float] | None = None  # x0, x1, y0, y1 for free objects
    yaw: tuple[float, float] = (0.0, 0.0)
    pos: tuple[float, float] | None = None  # x, y for fixtures
    heading: float = 0.0  # fixture yaw (rad)
    joint: float = 0.0  # initial value of the articulated joint


@dataclass(frozen=True)
class TaskSpec:
    """One task: its scene, overrides of the catalogue, success predicates and expert plan."""

    index: int
    name: str
    instruction: str
    objects: tuple[ObjectSpec, ...]
    success: tuple[tuple[Any, ...], ...]
    plan: tuple[tuple[Any, ...], ...]
    pre: tuple[tuple[str, str], ...] = ()  # chain subtasks: symbolic preconditions
    post: tuple[tuple[str, str], ...] = ()  # and effects


@dataclass(frozen=True)
class ShiftSpec:
    """The ``shifted`` variant: wider placement regions, extra distractors, observation noise."""

    region_grow: float
    distractors: tuple[ObjectSpec, ...]
    obs_noise: float


@dataclass(frozen=True)
class SuiteSpec:
    """A whole suite."""

    name: str
    step_budget: int
    seed: int
    num_init_states: int
    tasks: tuple[TaskSpec, ...]
    shifted: ShiftSpec
    benchmark: str | None = None  # Meta-World suites: MT10 / MT50 (kinds/metaworld/tasks.py)
    calibration_init_states: int = 0
    """Init states after the evaluation ones (indices num_init_states ..
    num_init_states + this - 1), drawn by the same seeded rule, that no evaluation uses:
    ``calibrate`` tunes guidance on them. Random resets never draw them."""

    @property
    def total_init_states(self) -> int:
        """Every evaluation and calibration init-state index is below this."""
        return self.num_init_states + self.calibration_init_states

    def role_of(self, index: int) -> str:
        """``evaluation``, ``calibration`` or ``training``: what init state ``index`` is for."""
        if index < self.num_init_states:
            return "evaluation"
        return "calibration" if index < self.total_init_states else "training"

    def check_init_state(self, index: Any) -> int:
        """Validates an init-state index of any role (evaluation ``0 ..
        num_init_states - 1``, calibration up to ``total_init_states - 1``, training from
        :data:`TRAINING_INIT_START`); anything else raises :class:`ConfigError` naming the ranges."""
        ok = isinstance(index, (int, np.integer)) and not isinstance(index, bool) and (
            0 <= int(index) < self.total_init_states or TRAINING_INIT_START <= int(index) < TRAINING_INIT_START + TRAINING_INIT_STATES)
        if not ok:
            raise ConfigError(f"init_state must be an integer in [0, {self.total_init_states}) (evaluation and calibration) "
                              f"or in [{TRAINING_INIT_START}, {TRAINING_INIT_START + TRAINING_INIT_STATES}) (training), got {index!r}")
        return int(index)

    def task(self, key: int | str) -> TaskSpec:
        """A task by index or name; unknown keys raise :class:`ConfigError` listing the valid ones."""
        if isinstance(key, int) and not isinstance(key, bool):
            if 0 <= key < len(self.tasks):
                return self.tasks[key]
            raise ConfigError(f"task index {key} out of range [0, {len(self.tasks)}) for suite {self.name!r}")
        for t in self.tasks:
            if t.name == key:
                return t
        raise ConfigError(f"unknown task {key!r} in suite {self.name!r}; valid tasks: {[t.name for t in self.tasks]}")


def _object(name: str, raw: dict[str, Any]) -> ObjectSpec:
    kind(raw["kind"])  # validates the kind early, with the list of valid kinds
    return ObjectSpec(
        name=name,
        kind=raw["kind"],
        color=raw.get("color"),
        size=tuple(raw["size"]) if "size" in raw else None,
        region=tuple(raw["region"]) if "region" in raw else None,
        yaw=tuple(raw.get("yaw", (0.0, 0.0))),
        pos=tuple(raw["pos"]) if "pos" in raw else None,
        heading=float(raw.get("heading", 0.0)),
        joint=float(raw.get("joint", 0.0)),
    )


def _override(obj: ObjectSpec, regions: dict[str, Any], joints: dict[str, Any]) -> ObjectSpec:
    fields = obj.__dict__.copy()
    if obj.name in regions:
        fields["region"] = tuple(regions[obj.name])
    if obj.name in joints:
        fields["joint"] = float(joints[obj.name])
    return ObjectSpec(**fields)


def parse_suite(raw: dict[str, Any]) -> SuiteSpec:
    """Builds a :class:`SuiteSpec` from a parsed TOML document."""
    try:
        catalogue = {n: _object(n, o) for n, o in raw["objects"].items()}
        tasks = []
        for i, t in enumerate(raw["tasks"]):
            names = t.get("scene", raw["scene"])
            unknown = [n for n in names if n not in catalogue]
            if unknown:
                raise ConfigError(f"task {t['name']!r} names unknown objects {unknown}; catalogue: {sorted(catalogue)}")
            objs = tuple(_override(catalogue[n], t.get("regions", {}), t.get("joints", {})) for n in names)
            tasks.append(
                TaskSpec(
                    index=i,
                    name=t["name"],
                    instruction=t["instruction"],
                    objects=objs,
                    success=tuple(tuple(p) for p in t["success"]),
                    plan=tuple(tuple(s) for s in t["plan"]),
                    pre=tuple(sorted(t.get("pre", {}).items())),
                    post=tuple(sorted(t.get("post", {}).items())),
                )
            )
        sh = raw.get("shifted", {})
        shifted = ShiftSpec(
            region_grow=float(sh.get("region_grow", 0.0)),
            distractors=tuple(_object(n, o) for n, o in sh.get("distractors", {}).items()),
            obs_noise=float(sh.get("obs_noise", 0.0)),
        )
        return SuiteSpec(
            name=raw["name"],
            step_budget=int(raw["step_budget"]),
            seed=int(raw["seed"]),
            num_init_states=int(raw.get("num_init_states", 50)),
            calibration_init_states=int(raw.get("calibration_init_states", CALIBRATION_INIT_STATES)),
            tasks=tuple(tasks),
            shifted=shifted,
        )
    except KeyError as e:
        raise ConfigError(f"suite definition lacks the key {e}") from None


def suite_names() -> list[str]:
    """The names of all suite files (``suites/*.toml``)."""
    return sorted(p.stem for p in suites_dir().glob("*.toml"))


#: The Meta-World benchmarks a suite file may name.
BENCHMARKS = ("MT10", "MT50")
#: Variations Meta-World draws per task.
N_VARIATIONS = 50


def parse_benchmark_suite(raw: dict[str, Any]) -> SuiteSpec:
    """A :class:`SuiteSpec` from a Meta-World suite file (tasks without scenes or plans:
    Meta-World owns the scene, the success signal and the scripted policy; its task
    variations are :mod:`prigo_harness.kinds.metaworld.tasks`'s)."""
    try:
        bench = raw["benchmark"]
        if bench not in BENCHMARKS:
            raise ConfigError(f"unknown Meta-World benchmark {bench!r}; valid: {', '.join(BENCHMARKS)}")
        n = int(raw["num_init_states"])
        if not 1 <= n <= N_VARIATIONS:
            raise ConfigError(f"num_init_states must be in 1..{N_VARIATIONS} (Meta-World's variations), got {n}")
        tasks = tuple(
            TaskSpec(index=i, name=t["name"], instruction=t["instruction"], objects=(), success=(), plan=())
            for i, t in enumerate(raw["tasks"])
        )
        return SuiteSpec(
            name=raw["name"], step_budget=int(raw["step_budget"]), seed=int(raw["seed"]), num_init_states=n,
            tasks=tasks, shifted=ShiftSpec(region_grow=0.0, distractors=(), obs_noise=0.0), benchmark=bench,
        )
    except KeyError as e:
        raise ConfigError(f"Meta-World suite definition lacks the key {e}") from None



@cache
def load_suite(name: str) -> SuiteSpec:
    """Loads ``suites/<name>.toml``; an unknown name raises :class:`ConfigError` listing the suites."""
    names = suite_names()
    if name not in names:
        raise ConfigError(f"unknown suite {name!r}; valid suites: {names}")
    with open(suites_dir() / f"{name}.toml", "rb") as f:
        raw = tomllib.load(f)
    if "benchmark" in raw:
        return parse_benchmark_suite(raw)
    return parse_suite(raw)
