"""`python -m prigo_harness run`: the paired PG / no-PG benchmark, its records and tables.

    python -m prigo_harness run [--profile quick|full|nightly] [--suites ...] [--policies dp,fp]
        [--arms pg,nopg] [--ablation] [--episodes N] [--workers N] [--out DIR] [--resume] [--seed S]
        [--executor serial|process|ray] [--address HOST:PORT]

The resolved config is printed and saved in ``manifest.json`` (with its hash, package
versions and the protocol) before any episode runs; each finished episode is appended to
``records.jsonl`` (flushed, fsynced). ``--resume`` skips the episodes already recorded;
a folder holding another config's run is refused. Tables (CSV, Markdown, JSON, by the
Rust core) and plots go to ``<out>/tables``. Bad input exits with code 2.

``--executor ray`` runs one Ray actor per worker, on a local instance or, with
``--address``, on a cluster (:mod:`prigo_harness.run.executors.ray`); the connection and the
actors are checked before anything is written.
"""

from __future__ import annotations

import argparse
import datetime as dt
import importlib.metadata as md
import json
import sys
import time
from collections import defaultdict
from pathlib import Path
from typing import Any, Dict, List, Optional

from .. import _core
from ..envs import CHAIN_SUITE
from ..envs.spec import load_suite
from .worker import guidance_for
from ..errors import ConfigError, PriGoError, RecordsError
from .executors import EXECUTORS, connect, execute
from .records import MANIFEST, RECORDS, RecordsWriter, read_records, write_json_atomic
from .config import EpisodeKey, config_hash, episodes, resolve


def _list(s: Optional[str]) -> Optional[List[str]]:
    return None if s is None else [v for v in s.replace(",", " ").split() if v]


def parse_args(argv: Optional[List[str]]) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="python -m prigo_harness run", description=__doc__.splitlines()[0])
    p.add_argument("--profile", default="quick", help="profile in suites/profiles.toml (quick, full, nightly)")
    p.add_argument("--suites", help="comma-separated suites (default: the profile's)")
    p.add_argument("--policies", help="comma-separated: dp, fp")
    p.add_argument("--arms", help="comma-separated: nopg, pg")
    p.add_argument("--ablation", action="store_true", default=None, help="add PG with the no_push_pull and no_hybrid taxonomies")
    p.add_argument("--episodes", type=int, help="init states per task (and chains per arm unless --chains)")
    p.add_argument("--chains", type=int, help="chains per arm (default: the profile's, or --episodes)")
    p.add_argument("--tasks", help="comma-separated task indices (default: the profile's)")
    p.add_argument("--step-budget", type=int, help="override every suite's step budget (smoke runs)")
    p.add_argument("--stepping",
                   help="native (default: the control step in the Rust core) or robosuite (its Python controller)")
    p.add_argument("--guidance", action="append", metavar="KEY=VALUE",
                   help="override one [guidance] setting of suites/profiles.toml, e.g. eta=0.5 (repeatable)")
    p.add_argument("--workers", type=int, help="worker processes")
    p.add_argument("--executor", default="process", choices=EXECUTORS)
    p.add_argument("--address", help="Ray cluster to run on, HOST:PORT of its head (--executor ray; default: a local instance)")
    p.add_argument("--connect-timeout", type=float, help="seconds to wait for the Ray cluster to answer (default 30)")
    p.add_argument("--out", help="run folder (default runs/<profile>-<time>; nightly: results/nightly/<date>)")
    p.add_argument("--resume", action="store_true", help="continue the run in --out")
    p.add_argument("--seed", type=int, help="run seed (replaces the profile's seeds)")
    p.add_argument("--checkpoints", help="checkpoint folder (default: the shipped ones)")
    p.add_argument("--no-progress", action="store_true")
    return p.parse_args(argv)


def overrides(a: argparse.Namespace) -> Dict[str, Any]:
    o: Dict[str, Any] = {
        "suites": _list(a.suites),
        "policies": _list(a.policies),
        "arms": _list(a.arms),
        "ablation": a.ablation,
        "workers": a.workers,
        "seeds": None if a.seed is None else [a.seed],
        "tasks": None if a.tasks is None else [int(t) for t in _list(a.tasks)],
        "step_budget": a.step_budget,
        "stepping": a.stepping,
    }
    if a.episodes is not None:
        o["init_states"] = a.episodes
        o["chains"] = a.episodes
    if a.chains is not None:
        o["chains"] = a.chains
    if a.guidance:
        o["guidance"] = dict(_setting(kv) for kv in a.guidance)
    return o


def _setting(kv: str) -> tuple:
    """KEY=VALUE with VALUE read as JSON where it parses (numbers, lists), else a string."""
    key, sep, value = kv.partition("=")
    if not sep or not key:
        raise ConfigError(f"--guidance expects KEY=VALUE, got {kv!r}")
    try:
        return key, json.loads(value)
    except json.JSONDecodeError:
        return key, value


def versions() -> Dict[str, str]:
    out = {"prigo": _core.__version__}
    for pkg in ("mujoco", "robosuite", "gymnasium", "numpy"):
        try:
            out[pkg] = md.version(pkg)
        except md.PackageNotFoundError:
            out[pkg] = "absent"
    return out


def protocol(cfg: Dict[str, Any]) -> Dict[str, Any]:
    budgets = {s: cfg.get("step_budget") or load_suite(s).step_budget for s in cfg["suites"]}
    return {
        "step_budgets": budgets,
        "step_budget_unit": {s: ("per subtask" if s == CHAIN_SUITE else "per episode") for s in cfg["suites"]},
        "n_action_steps": cfg["n_action_steps"],
        "seeds": cfg["seeds"],
        "env_seed": "crc32(suite/task/init_state/chain) xor seed * 0x9E3779B1",
    }


def manifest(cfg: Dict[str, Any], checkpoints: Dict[str, Any]) -> Dict[str, Any]:
    return {
        "config": cfg,
        "config_hash": config_hash(cfg),
        "versions": versions(),
        "protocol": protocol(cfg),
        "checkpoints": checkpoints,
        "created": dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds"),
    }


def preflight(cfg: Dict[str, Any], root: Optional[str]) -> Dict[str, Any]:
    """Loads every needed checkpoint once before any episode (a bad one fails the run
    up front, exit 2) and returns their thresholds and training-data hashes."""
    from ..policies import checkpoints

    info: Dict[str, Any] = {}
    for suite in cfg["suites"]:
        for name in cfg["policies"]:
            p = checkpoints.load_policy(suite, name, root=root)
            info[f"{suite}/{name}"] = {"horizon": p.horizon, "action_dim": p.action_dim}
        if "pg" in cfg["arms"]:
            taxes = ["full"] + (["no_push_pull", "no_hybrid"] if cfg.get("ablation") else [])
            for t in taxes:
                n = checkpoints.load_panet(suite, t, root=root)
                info[f"{suite}/panet_{t}"] = {"thresholds": list(n.thresholds), "horizon": n.horizon}
                guidance_for(cfg, t, tuple(n.thresholds))  # bad settings fail here, not per episode
    return info


class Progress:
    """tqdm bar with each arm's running success (or chain length) in its postfix."""

    def __init__(self, total: int, initial: int, enabled: bool) -> None:
        from tqdm import tqdm

        self.bar = tqdm(total=total, initial=initial, disable=not enabled, unit="ep", dynamic_ncols=True)
        self.score: Dict[str, List[float]] = defaultdict(list)

    def update(self, rec: Dict[str, Any]) -> None:
        arm = rec["arm"] if rec["arm"] == "nopg" else f"pg/{rec['taxonomy']}"
        if "success" in rec:
            self.score[arm].append(float(rec["success"]))
        self.bar.set_postfix({a: f"{100 * sum(v) / len(v):.0f}%" for a, v in sorted(self.score.items())}, refresh=False)
        self.bar.update(1)

    def close(self) -> None:
        self.bar.close()


def default_out(cfg: Dict[str, Any]) -> Path:
    if cfg["profile"] == "nightly":
        return Path("results/nightly") / dt.date.today().isoformat()
    return Path("runs") / f"{cfg['profile']}-{time.strftime('%Y%m%d-%H%M%S')}"


def prepare(out: Path, man: Dict[str, Any], resume: bool) -> List[Dict[str, Any]]:
    """Writes the manifest of a new run, or checks a resumed one; returns its records."""
    out.mkdir(parents=True, exist_ok=True)
    path = out / MANIFEST
    if path.exists():
        old = json.loads(path.read_text())
        if not resume:
            raise RecordsError(f"{out} already holds a run; pass --resume to continue it or choose another --out")
        if old.get("config_hash") != man["config_hash"]:
            raise RecordsError(
                f"{out} holds a run of another config (hash {old.get('config_hash')}, this one {man['config_hash']}); nothing was changed"
            )
        return read_records(out / RECORDS)
    if (out / RECORDS).exists():
        raise RecordsError(f"{out} has records but no manifest; refusing to mix runs")
    write_json_atomic(path, man)
    return []


def write_tables(out: Path) -> str:
    md_text = _core.write_tables(str(out / RECORDS), str(out / "tables"))
    try:
        from .plots import plot_all

        plot_all(out)
    except ImportError:  # matplotlib is optional for the tables themselves
        pass
    return md_text


def main(argv: Optional[List[str]] = None) -> int:
    a = parse_args(argv)
    session = None
    try:
        cfg = resolve(a.profile, overrides(a))
        out = Path(a.out) if a.out else default_out(cfg)
        checkpoints = preflight(cfg, a.checkpoints)
        man = manifest(cfg, checkpoints)
        print(json.dumps({"config": cfg, "config_hash": man["config_hash"], "out": str(out)}, indent=2))
        # Ray is connected and its workers built before the run folder is touched.
        session = connect(a.executor, cfg["workers"], cfg, a.checkpoints, a.address, a.connect_timeout)
        done = prepare(out, man, a.resume)
    except PriGoError as e:
        if session is not None:
            session.close()
        print(f"error: {e}", file=sys.stderr)
        return 2
    try:
        return _run(a, cfg, out, done, session)
    finally:
        if session is not None:
            session.close()


def _run(a: argparse.Namespace, cfg: Dict[str, Any], out: Path, done: List[Dict[str, Any]], session: Any) -> int:
    have = {EpisodeKey.of(r) for r in done}
    todo = [k for k in episodes(cfg) if k not in have]
    print(f"{len(todo)} episodes to run ({len(have)} already recorded), {cfg['workers']} worker(s)", file=sys.stderr)
    writer = RecordsWriter(out / RECORDS)
    progress = Progress(len(todo) + len(have), len(have), not a.no_progress)
    try:
        for rec in execute(a.executor, cfg, todo, cfg["workers"], a.checkpoints, session=session):
            writer.write(rec)
            progress.update(rec)
    except KeyboardInterrupt:
        progress.close()
        writer.close()
        print(f"\ninterrupted; the records so far are in {out / RECORDS}; continue with --resume --out {out}", file=sys.stderr)
        return 130
    progress.close()
    writer.close()
    print(write_tables(out))
    print(f"records, tables and plots: {out}", file=sys.stderr)
    return 0


def tables_main(argv: Optional[List[str]] = None) -> int:
    """`python -m prigo_harness tables RUN_DIR`: re-render tables and plots from records;
    `tables --trend DIR`: the nightly trend over DIR's run folders (:mod:`prigo_harness.run.trend`)."""
    p = argparse.ArgumentParser(prog="python -m prigo_harness tables")
    p.add_argument("run", nargs="?", help="run folder holding records.jsonl")
    p.add_argument("--trend", metavar="DIR", help="folder of nightly run folders (e.g. results/nightly): trend.md, .csv, .png")
    p.add_argument("--alpha", type=float, default=0.05, help="significance level of the night-to-night flags (--trend)")
    a = p.parse_args(argv)
    if (a.run is None) == (a.trend is None):
        p.error("give either a run folder or --trend DIR")
    try:
        if a.trend is not None:
            from .trend import write_trend

            print(write_trend(Path(a.trend), a.alpha))
            print(f"trend.md, trend.csv, trend.png: {a.trend}", file=sys.stderr)
        else:
            print(write_tables(Path(a.run)))
    except PriGoError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0
