"""``python -m prigo_harness calibrate``: choose the guidance settings of each policy on
calibration init states that no evaluation uses, and write them as a guidance profile
for ``run --guidance-profile FILE``.

The grid is a product over :class:`~prigo_harness.run.config.GuidanceSettings` keys
(``--grid KEY=V1,V2`` or ``--grid 'window=[[0,1],[0.5,1]]'``; without ``--grid``,
:data:`DEFAULT_GRID` over the keys GuidanceSettings has). Every setting is one ordinary
run (``run.runner``: its pool, records, manifest and resume) of the guided arms of one
policy, in ``OUT/parts/``; the unguided arm does not depend on guidance, so it runs once
per rung for all settings, and the pairs form by episode key (same init state, env seed
and noise: common random numbers).

Successive halving over init states: rung r adds init states so that a setting of rung
r has run 1, 2, 4, ... of them (capped at ``--init-states``), every task of every suite
each; after each rung the better half of each policy's settings (by the choice rule)
goes on. With ``--budget-min N`` the grid is sized by the cost per episode measured so
far (the first rung's unguided run, then each guided run): the settings entering are
the first n of a seeded random order of the grid, n the largest (at least 2) whose first
rung and first halving fit in the time left, re-sized after each setting of the first
rung (n only grows); later rungs run while the budget lasts, and a rung stops before a
run whose projected time would overrun it.

``--dp-sampler ddpm`` calibrates the reference DP sampled by DDPM-100 as its own policy
kind (ten times DDIM-10's guided updates per chunk): its choice is the profile's
``[guidance.dp_ddpm]`` table, which ``run --dp-sampler ddpm`` reads. ``--update-profile
FILE`` also writes the chosen tables into FILE, keeping its other kinds' tables, so one
profile holds every kind's calibration.

Choice rule (per policy, written in the report): among the settings that reached the
last rung, the largest mean paired gain of the ``--choose-by`` arm (pg by default: the
PANet target) over all their calibration pairs; ties go to the smaller eta, then to the
earlier grid position.
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import itertools
import json
import math
import random
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence, Tuple, get_type_hints

from .. import console
from ..cli import command_parser
from ..envs.spec import load_suite
from ..errors import ConfigError, PriGoError
from ..run.arguments import guidance_settings
from ..run.config import GuidanceSettings, RunConfig, Runtime, build, coerce, load
from ..run.guidance_profile import read_guidance_profile
from ..run.executors.pool import WorkerPool
from ..run.records import RECORDS, read_records, seal_records, write_json_atomic
from ..run.runner import LOG, open_run, pending, record_episodes
from ..suite_kinds import kind_of
from ..vocabulary import GUIDED_ARMS
from .report import summarize

#: The issue's grid; a key enters only where GuidanceSettings has the field.
DEFAULT_GRID: Tuple[Tuple[str, Tuple[Any, ...]], ...] = (
    ("scores", ("paper", "calibrated")),
    ("temperature", (0.1, 0.5)),
    ("eta", (0.01, 0.03, 0.1, 0.3, 1.0)),
    ("step_rule", ("raw", "bounded", "backtracking")),
    ("eta_schedule", ("constant", "noise_level")),
    ("window", ((0.0, 1.0), (0.5, 1.0))),
)
#: Before the first guided part is measured, a guided episode is assumed to cost this
#: many unguided ones (the oracle's look-ahead steps a scratch copy of the scene).
GUIDED_COST_GUESS = 2.0


def guidance_keys() -> Dict[str, Any]:
    return get_type_hints(GuidanceSettings)


def default_grid() -> Dict[str, Tuple[Any, ...]]:
    keys = guidance_keys()
    return {k: v for k, v in DEFAULT_GRID if k in keys}


def parse_grid(pairs: Sequence[str]) -> Dict[str, Tuple[Any, ...]]:
    """``KEY=V1,V2`` (or ``KEY=[json values]``) entries -> key -> values, each value
    coerced to the field's type; unknown keys, bad values or no values: ConfigError."""
    keys = guidance_keys()
    grid: Dict[str, Tuple[Any, ...]] = {}
    for entry in pairs:
        key, sep, text = entry.partition("=")
        key, text = key.strip(), text.strip()
        if not sep or not key or not text:
            raise ConfigError(f"--grid expects KEY=V1,V2,..., got {entry!r}")
        if key not in keys:
            raise ConfigError(f"unknown grid key {key!r}; valid: {', '.join(keys)}")
        if text.startswith("["):
            try:
                raw = json.loads(text)
            except json.JSONDecodeError:
                raise ConfigError(f"grid.{key}: not a JSON list: {text!r}") from None
            raw = raw if isinstance(raw, list) else [raw]
        else:
            raw = [v for v in text.split(",") if v.strip()]
        values = [coerce(keys[key], v.strip() if isinstance(v, str) else v, f"grid.{key}[{i}]") for i, v in enumerate(raw)]
        if not values:
            raise ConfigError(f"grid.{key} has no values")
        grid[key] = tuple(dict.fromkeys(values))  # duplicates once, order kept
    return grid


@dataclass(frozen=True)
class Setting:
    index: int
    values: Dict[str, Any]
    """The swept keys' values."""
    guidance: GuidanceSettings

    @property
    def slug(self) -> str:
        digest = hashlib.sha256(json.dumps(dataclasses.asdict(self.guidance), sort_keys=True).encode()).hexdigest()[:8]
        return f"g{self.index:03d}-{digest}"

    @property
    def label(self) -> str:
        return " ".join(f"{k}={list(v) if isinstance(v, tuple) else v}" for k, v in self.values.items())


def expand(grid: Dict[str, Tuple[Any, ...]], base: GuidanceSettings) -> List[Setting]:
    """Every combination, on top of ``base`` (the profile's and ``--guidance``'s)."""
    out = []
    for i, combo in enumerate(itertools.product(*grid.values())):
        values = dict(zip(grid, combo))
        g = build(GuidanceSettings, {**dataclasses.asdict(base), **values}, "grid.")
        out.append(Setting(i, values, g))
    return out


def ladder(n_states: int) -> List[Tuple[int, int]]:
    """(offset, count) of the init states each rung adds, so that after rung r a setting
    has run min(2^r, n_states) of them.

    >>> ladder(10)
    [(0, 1), (1, 1), (2, 2), (4, 4), (8, 2)]
    """
    out, have = [], 0
    while have < n_states:
        size = min(max(1, 2 * have), n_states)
        out.append((have, size - have))
        have = size
    return out


@dataclass
class Clock:
    """The sitting's budget and the measured cost per episode (seconds, wall)."""

    budget_s: Optional[float]
    start: float = field(default_factory=time.perf_counter)
    nopg_s: List[float] = field(default_factory=lambda: [0.0, 0.0])  # seconds, episodes
    guided_s: List[float] = field(default_factory=lambda: [0.0, 0.0])

    def per_episode(self, guided: bool) -> float:
        s, n = self.guided_s if guided else self.nopg_s
        if n:
            return s / n
        s, n = self.nopg_s
        return (s / n if n else 1.0) * (GUIDED_COST_GUESS if guided else 1.0)

    def left(self) -> float:
        return math.inf if self.budget_s is None else self.budget_s - (time.perf_counter() - self.start)


class Calibration:
    """One calibration: its parts' configs, the halving, the choice and the report."""

    def __init__(self, base: RunConfig, rt: Runtime, settings: List[Setting], arms: Tuple[str, ...], choose_by: str,
                 first: int, n_states: int, out: Path, budget_min: Optional[float], update_profile: Optional[Path] = None) -> None:
        self.base, self.rt, self.settings, self.arms, self.choose_by = base, rt, settings, arms, choose_by
        self.first, self.n_states, self.out = first, n_states, out
        self.update_profile = update_profile
        self.budget_min = budget_min
        self.clock = Clock(None if budget_min is None else 60.0 * budget_min)
        self.rungs = ladder(n_states)
        self.nopg: List[Dict[str, Any]] = []
        self.guided: Dict[Tuple[str, str], List[Dict[str, Any]]] = {}
        self.reached: Dict[Tuple[str, str], int] = {}
        self.rung0: Dict[Tuple[str, str], Dict[str, Any]] = {}
        self.parts: List[Dict[str, Any]] = []
        self.entered: List[Setting] = settings
        self.stopped: Optional[str] = None
        # One pool of worker processes for every part: each part only rebuilds the
        # workers' models and envs, not the processes (a pool's start-up is seconds).
        self.pool = WorkerPool(rt.workers, rt.checkpoints) if rt.workers > 1 else None

    # --------------------------------------------------------------- configs
    def part_config(self, rung: int, policies: Tuple[str, ...], arms: Tuple[str, ...], guidance: GuidanceSettings) -> RunConfig:
        offset, count = self.rungs[rung]
        return dataclasses.replace(self.base, policies=policies, arms=arms, guidance=guidance,
                                   first_init_state=self.first + offset, n_init_states=count, policy_guidance=())

    def check(self) -> None:
        """Every part's config is valid before anything runs (ConfigError otherwise)."""
        for s in self.settings:
            self.part_config(0, self.base.policies[:1], self.arms, s.guidance)
        dataclasses.replace(self.base, first_init_state=self.first, n_init_states=self.n_states)  # the whole range

    def run_part(self, cfg: RunConfig, name: str) -> List[Dict[str, Any]]:
        folder = self.out / "parts" / name
        t0 = time.perf_counter()
        _, _, done = open_run(cfg, self.rt, folder, resume=True)  # the process executor: no session
        todo, n_have = pending(cfg, done)
        if todo:
            record_episodes(cfg, self.rt, folder, todo, n_have, self.pool, bar=False)
        seal_records(folder)  # as a finished run is (a resumed part lost its seal in open_run)
        wall = time.perf_counter() - t0
        records = read_records(folder / RECORDS)
        cost = self.clock.guided_s if cfg.taxonomies else self.clock.nopg_s
        if todo:  # resumed parts cost nothing and say nothing about the cost
            cost[0] += wall
            cost[1] += len(todo)
        self.parts.append({"part": name, "episodes": len(records), "ran": len(todo), "wall_s": round(wall, 2)})
        return records

    # --------------------------------------------------------------- scoring
    def records_of(self, policy: str, s: Setting) -> List[Dict[str, Any]]:
        return [r for r in self.nopg if r["policy"] == policy] + self.guided.get((policy, s.slug), [])

    def rank_key(self, policy: str, s: Setting) -> Tuple[float, float, int]:
        """The choice rule: larger gain first, then smaller eta, then grid order."""
        return (-summarize(self.records_of(policy, s), self.choose_by).gain, s.guidance.eta, s.index)

    def projected_s(self, n: int, done: int = 0) -> float:
        """Seconds from here for ``n`` settings in the first rung (``done`` of them run
        already) and the first halving (rung 1 for the better half)."""
        guided, unguided = self.clock.per_episode(True), self.clock.per_episode(False)
        policies, arms = len(self.base.policies), len(self.arms)
        total = policies * (n - done) * self.units(self.rungs[0][1]) * arms * guided
        if len(self.rungs) > 1:
            units = self.units(self.rungs[1][1])
            total += policies * units * (unguided + math.ceil(n / 2) * arms * guided)
        return total

    def units(self, count: int) -> int:
        """Episodes per policy and arm of a part of ``count`` init states."""
        n_tasks = sum(len(load_suite(s).tasks) if self.base.tasks == "all" else len(self.base.tasks) for s in self.base.suites)
        return n_tasks * count * len(self.base.seeds)

    def size_grid(self, done: int) -> None:
        """With a budget, before the first rung and after each of its settings: the
        settings entering are the first n of a seeded random order of the grid, n the
        largest (at least 2) whose first rung and first halving fit in the time left at
        the cost measured so far; n only grows. Kept in plan.json, so a resumed
        calibration enters at least the same settings."""
        plan = self.out / "plan.json"
        if done == 0 and plan.exists():
            slugs = json.loads(plan.read_text())["entered"]
            by_slug = {s.slug: s for s in self.settings}
            self.entered = [by_slug[x] for x in slugs if x in by_slug]
        elif done == 0 and self.budget_min is not None:
            self.entered = []
        if self.budget_min is not None:
            order = self.entered + [self.settings[i] for i in random.Random(self.base.seeds[0]).sample(range(len(self.settings)), len(self.settings))
                                    if self.settings[i] not in self.entered]
            n = len(self.entered)
            while n < len(order) and (n < 2 or self.projected_s(n + 1, done) <= self.clock.left()):
                n += 1
            if n > len(self.entered) or done == 0:
                print(f"calibrate: {n} of {len(self.settings)} settings enter (first rung and halving projected "
                      f"{self.projected_s(n, done) / 60:.1f} min of {self.clock.left() / 60:.1f} left)", file=sys.stderr)
            self.entered = order[:n]
        write_json_atomic(plan, {"entered": [s.slug for s in self.entered]})

    # --------------------------------------------------------------- the halving
    def run(self) -> None:
        survivors: Dict[str, List[Setting]] = {}
        for r, (_, count) in enumerate(self.rungs):
            self.nopg += self.run_part(self.part_config(r, self.base.policies, ("nopg",), self.base.guidance), f"nopg-r{r}")
            if r == 0:
                self.size_grid(0)
            i = 0
            while i < len(self.entered):  # the first rung's list may grow as it runs
                s = self.entered[i]
                i += 1
                for p in self.base.policies:
                    if r > 0 and s not in survivors[p]:
                        continue
                    need = self.units(count) * len(self.arms) * self.clock.per_episode(True)
                    if need > self.clock.left():
                        self.stopped = f"budget: rung {r} stopped before {p} {s.slug} (needs ~{need:.0f} s, {self.clock.left():.0f} s left)"
                        print(f"calibrate: {self.stopped}", file=sys.stderr)
                        return
                    self.run_setting(r, p, s)
                if r == 0:
                    self.size_grid(i)
            if r + 1 < len(self.rungs):
                for p in self.base.policies:
                    ranked = sorted(self.entered if r == 0 else survivors[p], key=lambda s: self.rank_key(p, s))
                    survivors[p] = ranked[: max(1, math.ceil(len(ranked) / 2))]

    def run_setting(self, r: int, p: str, s: Setting) -> None:
        """Setting ``s``'s guided arms of policy ``p`` on rung ``r``'s init states."""
        recs = self.run_part(self.part_config(r, (p,), self.arms, s.guidance), f"{p}-{s.slug}-r{r}")
        self.guided.setdefault((p, s.slug), []).extend(recs)
        self.reached[(p, s.slug)] = r
        if r == 0:
            self.rung0[(p, s.slug)] = {a: summarize(self.records_of(p, s), a).as_dict() for a in self.arms}
        summary = summarize(self.records_of(p, s), self.choose_by)
        print(f"calibrate: rung {r} {p} {s.slug} {s.label}: {self.choose_by} {summary.success}/{summary.pairs} "
              f"vs nopg {summary.nopg_success}/{summary.pairs} (gain {100 * summary.gain:+.1f} pp), "
              f"{self.parts[-1]['wall_s']:.1f} s", file=sys.stderr)

    def chosen(self, policy: str) -> Optional[Setting]:
        ran = [s for s in self.settings if (policy, s.slug) in self.reached]
        if not ran:
            return None
        top = max(self.reached[(policy, s.slug)] for s in ran)
        return min((s for s in ran if self.reached[(policy, s.slug)] == top), key=lambda s: self.rank_key(policy, s))

    # --------------------------------------------------------------- outputs
    def rule(self) -> str:
        budget = "" if self.budget_min is None else (
            f"; with a budget of {self.budget_min:g} min, the first n settings of a seeded random order of the grid enter, "
            "n the largest whose first rung and first halving fit at the measured cost, and rungs run while the budget lasts")
        return (f"successive halving over the calibration init states (rungs of {[c for _, c in self.rungs]} new states, "
                f"the better half of each policy's settings goes on{budget}); chosen per policy: among the settings that "
                f"reached the last rung, the largest mean paired gain of the {self.choose_by} arm over all their "
                f"calibration pairs, ties to the smaller eta, then the earlier grid position")

    def write(self, command: str, wall_s: float) -> Path:
        """calibration.md / .json, the plots and profile.toml; the profile's path."""
        from .report import write_calibration

        return write_calibration(self, command, wall_s)


# ------------------------------------------------------------------ command line
def parser() -> argparse.ArgumentParser:
    p = command_parser("calibrate", "Choose guidance settings per policy on calibration init states; write a guidance profile.")
    p.add_argument("--profile", default="quick", help="the run profile the settings start from (its [guidance] table)")
    p.add_argument("--suites", default="libero_goal", help="comma-separated task suites (not chains)")
    p.add_argument("--tasks", help="comma-separated task indices (default all)")
    p.add_argument("--policies", default="dp,fp", help="comma-separated policies")
    p.add_argument("--arms", default="pg,oracle", help="guided arms beside nopg (pg, oracle)")
    p.add_argument("--choose-by", default=None, help="arm whose gain chooses (default pg if run, else oracle)")
    p.add_argument("--grid", action="append", metavar="KEY=V1,V2", help="a swept GuidanceSettings key (repeatable); "
                   "given, the grid is exactly these keys; default: " + "; ".join(f"{k}={list(v)}" for k, v in DEFAULT_GRID))
    p.add_argument("--guidance", action="append", metavar="KEY=VALUE", help="a fixed setting under every grid point")
    p.add_argument("--first-init-state", type=int, help="first calibration init state (default: the suite's first one, 50)")
    p.add_argument("--init-states", type=int, help="calibration init states per task (default: all the suite's, 10)")
    p.add_argument("--budget-min", type=float, help="minutes this sitting may take (successive halving sized to fit)")
    p.add_argument("--step-budget", help="override every suite's step budget (smoke runs)")
    p.add_argument("--dp-sampler", dest="dp_sampler", help="the reference DP's sampler: ddpm10 (default), ddim or ddpm (DDPM-100); a "
                   "DDPM-100 calibration writes the dp_ddpm table, which `run --dp-sampler ddpm` uses")
    p.add_argument("--update-profile", dest="update_profile", metavar="FILE", help="also write the chosen tables into this "
                   "guidance profile (made if missing), keeping its other policies' tables")
    p.add_argument("--seed", default="0", help="run seed")
    p.add_argument("--workers", default="2", help="worker processes")
    p.add_argument("--checkpoints", help="checkpoint folder (default: the shipped ones)")
    p.add_argument("--out", required=True, help="calibration folder (parts/, calibration.md/json, plots, profile.toml)")
    p.add_argument("--resume", action="store_true", help="continue the calibration in --out (finished runs are reused)")
    return p


def main(argv: Optional[List[str]] = None) -> int:
    t0 = time.perf_counter()
    try:
        cal, command = setup(argv)
    except PriGoError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    try:
        cal.run()
    except KeyboardInterrupt:
        print(f"\ninterrupted; continue with: {command} --resume", file=sys.stderr)
        return 130
    except PriGoError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2 if isinstance(e, ConfigError) else 3
    finally:
        if cal.pool is not None:
            cal.pool.close()
    profile = cal.write(command, time.perf_counter() - t0)
    print(f"calibration: {cal.out / 'calibration.md'}; guidance profile: {profile}", file=sys.stderr)
    return 0


def setup(argv: Optional[List[str]]) -> Tuple[Calibration, str]:
    a = parser().parse_args(argv)
    out = Path(a.out)
    if (out / "parts").exists() and not a.resume:
        raise ConfigError(f"{out} already holds a calibration; pass --resume to continue it or choose another --out")
    base = load(a.profile, guidance=guidance_settings(a.guidance), suites=a.suites, tasks=a.tasks, policies=a.policies,
                step_budget=a.step_budget, seeds=[a.seed], arms="nopg", dp_sampler=a.dp_sampler)
    if any(kind_of(s).chained for s in base.suites):
        raise ConfigError("calibrate runs task suites; chains have no init states to hold out")
    arms = coerce(Tuple[str, ...], a.arms, "arms")
    if not arms or any(x not in GUIDED_ARMS for x in arms):
        raise ConfigError(f"--arms: guided arms ({', '.join(GUIDED_ARMS)}), got {list(arms)}")
    choose_by = a.choose_by or ("pg" if "pg" in arms else "oracle")
    if choose_by not in arms:
        raise ConfigError(f"--choose-by {choose_by!r} must be one of the arms {list(arms)}")
    specs = [load_suite(s) for s in base.suites]
    first = a.first_init_state if a.first_init_state is not None else min(s.num_init_states for s in specs)
    n_states = a.init_states if a.init_states is not None else min(s.total_init_states for s in specs) - first
    if n_states < 1:
        raise ConfigError(f"no calibration init states from {first} (the suites have {min(s.total_init_states for s in specs)})")
    if a.budget_min is not None and not a.budget_min > 0:
        raise ConfigError(f"--budget-min must be > 0, got {a.budget_min}")
    grid = parse_grid(a.grid) if a.grid else default_grid()
    settings = expand(grid, base.guidance)
    rt = build(Runtime, {"workers": a.workers, **({"checkpoints": a.checkpoints} if a.checkpoints else {})}, "")
    update = Path(a.update_profile) if a.update_profile else None
    if update is not None and update.exists():
        read_guidance_profile(str(update))  # a bad file is refused before anything runs
    cal = Calibration(base, rt, settings, arms, choose_by, first, n_states, out, a.budget_min, update)
    cal.check()  # every part's config (init-state range included) is valid
    out.mkdir(parents=True, exist_ok=True)
    console.set_log_file(out / LOG, verbose=False)
    command = "python -m prigo_harness calibrate " + " ".join(argv if argv is not None else sys.argv[1:])
    return cal, command


__all__ = ["DEFAULT_GRID", "parse_grid", "expand", "ladder", "Calibration", "main"]
