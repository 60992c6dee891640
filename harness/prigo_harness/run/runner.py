"""`python -m prigo_harness run`: the paired PG / no-PG benchmark, its records and tables.

The config is built and validated once (:mod:`prigo_harness.run.arguments`,
:mod:`prigo_harness.run.config`), every checkpoint is loaded once up front, and the
manifest (config, its hash, package versions, the protocol) is written before any
episode runs; each finished episode is appended to ``records.jsonl`` (validated
against the core's record schema, flushed, fsynced). ``--resume`` skips the episodes
already recorded; a folder holding another config's run is refused. ``--reuse RUN`` takes
the episodes another run recorded under what reaches their arm (:mod:`.reuse`). Tables (CSV,
Markdown, JSON, by the Rust core) and plots go to ``<out>/tables``. Bad input exits
with code 2 and changes nothing.

``--executor ray`` runs one Ray actor per worker, on a local instance or, with
``--address``, on a cluster (:mod:`prigo_harness.run.executors.ray`); the connection
and the actors are checked before anything is written.
"""

from __future__ import annotations

import datetime as dt
import importlib.metadata as md
import json
import sys
import time
from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence, Tuple

from .. import _core, console
from ..envs.spec import load_suite
from ..errors import PriGoError, RecordsError
from ..envs.cameras import CONVENTION
from ..suite_kinds import kind_of
from ..vocabulary import camera_key
from .arguments import parse
from .config import RunConfig, Runtime
from .episodes import ENV_SEED_RULE, EpisodeKey, episode_keys
from .executors import connect, execute
from .machine import caveat, differences, machine
from .progress import Progress, header
from .records import MANIFEST, RECORDS, RecordsWriter, read_records, seal_records, write_json_atomic
from .tables import write_tables

LOG = "run.log"
#: Exit codes: 0 done, 2 bad input (nothing written), 3 stopped by a fault after records
#: were written (e.g. worker processes that keep dying), 130 interrupted (Ctrl-C).
EXIT_FAULT = 3


def versions() -> Dict[str, str]:
    out = {"prigo": _core.__version__}
    for pkg in ("mujoco", "robosuite", "gymnasium", "numpy"):
        try:
            out[pkg] = md.version(pkg)
        except md.PackageNotFoundError:
            out[pkg] = "absent"
    return out


def protocol(cfg: RunConfig) -> Dict[str, Any]:
    budgets = {s: cfg.step_budget or load_suite(s).step_budget for s in cfg.suites}
    return {
        "step_budgets": budgets,
        "step_budget_unit": {s: kind_of(s).step_budget_unit for s in cfg.suites},
        "n_action_steps": cfg.n_action_steps,
        "seeds": list(cfg.seeds),
        "env_seed": ENV_SEED_RULE,
        # What the policies observe besides the state (nothing rendered without cameras).
        **({"observation": {"cameras": {c: camera_key(c) for c in cfg.cameras}, "image_size": cfg.image_size,
                            "image_convention": CONVENTION}} if cfg.cameras else {}),
    }


def manifest(cfg: RunConfig, rt: Runtime, checkpoints: Dict[str, Any], training_states: Optional[Dict[str, Any]] = None) -> Dict[str, Any]:
    import dataclasses

    return {
        "config": cfg.to_dict(),
        "config_hash": cfg.hash(),
        "runtime": dataclasses.asdict(rt),
        "record_schema": int(_core.RECORD_SCHEMA_VERSION),
        "versions": versions(),
        # The CPU the floats come from (the GEMMs' kernels and blocking depend on it).
        "machine": machine(),
        "protocol": protocol(cfg),
        # Named before any episode runs: the tables test these at their own level.
        "primary": list(cfg.primary),
        # What each policy's guided arms run (derived from the config, so not hashed twice).
        "guidance_in_effect": {p: dataclasses.asdict(g) for p, g in cfg.guidance_in_effect().items()},
        "checkpoints": checkpoints,
        "training_states": training_states or {},
        "created": dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds"),
    }


def preflight(cfg: RunConfig, rt: Runtime) -> Tuple[Dict[str, Any], Dict[str, Any]]:
    """Loads every needed checkpoint once before any episode (a bad one fails the run
    up front, exit 2, as does one that learned from a state the run evaluates:
    :mod:`.training_states`); returns their shapes, thresholds and horizons, and apart
    (the manifest's ``training_states``: it depends on what the run covers) what each
    learned from against what the run evaluates."""
    from ..policies import checkpoints as ckpt
    from ..policies.factory import make_policy
    from ..vocabulary import Thresholds
    from .training_states import check, warn_unrecorded

    root = rt.checkpoints

    info: Dict[str, Any] = {}
    states: Dict[str, Any] = {}
    servers = cfg.server_map
    for suite in cfg.suites:
        for name in cfg.policies:
            p = make_policy(suite, name, servers=servers, root=root, dp_sampler=cfg.dp_sampler)
            if name in servers:  # loadable or reachable now, and who it is: the manifest records it
                where = {"server": p.url} if hasattr(p, "url") else {"checkpoint": p.checkpoint}
                info[f"{suite}/{name}"] = {"horizon": p.horizon, "action_dim": p.action_dim, **where, "identity": p.identity}
                p.close()
                continue
            info[f"{suite}/{name}"] = {"horizon": p.horizon, "action_dim": p.action_dim, "digest": ckpt.digest(suite, name, root=root)}
            states[f"{suite}/{name}"] = check(cfg, suite, name, p.model, rt.allow_training_states)
        for t in cfg.taxonomies:
            n = ckpt.load_panet(suite, t, root=root)
            info[f"{suite}/panet_{t}"] = {"thresholds": list(n.thresholds), "horizon": n.horizon,
                                          "digest": ckpt.digest(suite, f"panet_{t}", root=root)}
            states[f"{suite}/panet_{t}"] = check(cfg, suite, f"panet_{t}", n, rt.allow_training_states)
            for name in cfg.policies:  # a checkpoint's thresholds can still be bad
                cfg.guidance_for(name).build(t, Thresholds(*n.thresholds))
    warn_unrecorded(states)
    return info, states


def default_out(cfg: RunConfig) -> Path:
    if cfg.profile == "nightly":
        return Path("results/nightly") / dt.date.today().isoformat()
    return Path("runs") / f"{cfg.profile}-{time.strftime('%Y%m%d-%H%M%S')}"


def prepare(out: Path, man: Dict[str, Any], resume: bool) -> List[Dict[str, Any]]:
    """Writes the manifest of a new run, or checks a resumed one; returns its records."""
    path = out / MANIFEST
    if path.exists():
        old = json.loads(path.read_text())
        if not resume:
            raise RecordsError(f"{out} already holds a run; pass --resume to continue it or choose another --out")
        if old.get("config_hash") != man["config_hash"]:
            raise RecordsError(
                f"{out} holds a run of another config (hash {old.get('config_hash')}, this one {man['config_hash']}); nothing was changed"
            )
        for name, entry in man["checkpoints"].items():  # a served policy must still be the same one
            was = old.get("checkpoints", {}).get(name, {}).get("identity")
            if "identity" in entry and was != entry["identity"]:
                raise RecordsError(f"{out}: the policy served as {name} is not the one this run started with "
                                   f"(was {was}, now {entry['identity']}); nothing was changed")
            # A local checkpoint rebuilt in place (manifests before digests name none).
            was = old.get("checkpoints", {}).get(name, {}).get("digest")
            if "digest" in entry and was is not None and was != entry["digest"]:
                raise RecordsError(f"{out}: checkpoint {name} is not the one this run started with (was {was}, now "
                                   f"{entry['digest']}); rerun it into another --out; nothing was changed")
        changed = old.pop("records_digest", None) is not None  # it appends again: sealed anew when it ends
        here = man.get("machine", {})
        moved = differences(here, old.get("machine", {}))
        if moved:  # valid records still, but not the float-for-float continuation of one CPU
            print(f"warning: {out} was started on another CPU {caveat(moved)}", file=sys.stderr)
            if here not in old.get("resumed_on", []):  # each other CPU once
                old["resumed_on"] = old.get("resumed_on", []) + [here]
                changed = True
        if changed:
            write_json_atomic(path, old)
        return read_records(out / RECORDS)
    if (out / RECORDS).exists():
        raise RecordsError(f"{out} has records but no manifest; refusing to mix runs")
    out.mkdir(parents=True, exist_ok=True)
    write_json_atomic(path, man)
    return []


def main(argv: Optional[List[str]] = None) -> int:
    from ..serving.local import LocalServers

    local = LocalServers()  # `--policies NAME=lerobot-server:DIR`: servers this run starts and stops
    try:
        return _main(argv, local)
    finally:
        local.close()


def open_run(cfg: RunConfig, rt: Runtime, out: Path, resume: bool, reuse: Sequence[Path] = ()
             ) -> Tuple[Dict[str, Any], Any, List[Dict[str, Any]]]:
    """(manifest, Ray session or None, records already there) of the run of ``cfg`` in
    ``out``, after every check, the ``--reuse`` folders' included (PriGoError before
    anything is written on bad input)."""
    checkpoints, states = preflight(cfg, rt)
    man = manifest(cfg, rt, checkpoints, states)
    if reuse:
        from .reuse import check_reusable

        check_reusable(man, reuse)
    # Ray is connected and its workers built before the run folder is touched.
    session = connect(rt, cfg)
    try:
        return man, session, prepare(out, man, resume)
    except BaseException:
        if session is not None:
            session.close()
        raise


def pending(cfg: RunConfig, done: List[Dict[str, Any]]) -> Tuple[List[EpisodeKey], int]:
    """(the keys still to run, how many are recorded): a policy server's failure is not
    the episode's, so --resume runs those episodes again."""
    have = {EpisodeKey.of(r) for r in done if r.get("error", {}).get("type") != "ServerError"}
    return [k for k in episode_keys(cfg) if k not in have], len(have)


def take_reused(cfg: RunConfig, man: Dict[str, Any], out: Path, runs: List[Path], todo: List[EpisodeKey],
                n_have: int) -> Tuple[List[EpisodeKey], int]:
    """Appends the records of ``todo``'s keys that ``runs`` hold under what reaches their
    arm (:mod:`prigo_harness.run.reuse`) and notes them in the manifest's
    ``reused_from``; returns what is left to run and how many are recorded now."""
    from .reuse import reusable

    records, summary = reusable(cfg, man, runs, todo)
    if records:
        writer = RecordsWriter(out / RECORDS)
        try:
            for rec in records:
                writer.write(rec)
        finally:
            writer.close()
        path = out / MANIFEST
        written = json.loads(path.read_text())
        written["reused_from"] = written.get("reused_from", []) + [s for s in summary if s["episodes"]]
        write_json_atomic(path, written)
    got = {EpisodeKey.of(rec) for rec in records}
    for s in summary:
        print(f"reuse: {s['episodes']} episode(s) from {s['run']}", file=sys.stderr)
        if s.get("changed_checkpoints"):
            changed = "; ".join(f"{name}: {why}" for name, why in s["changed_checkpoints"].items())
            print(f"reuse: {s['not_reused']} record(s) of {s['run']} run again, their checkpoints changed ({changed}, there -> here)", file=sys.stderr)
        if s.get("machine_differs") and s["episodes"]:
            print(f"warning: reuse: {s['run']} ran on another CPU {caveat(s['machine_differs'])}", file=sys.stderr)
    return [k for k in todo if k not in got], n_have + len(got)


def _main(argv: Optional[List[str]], local: Any) -> int:
    session = None
    try:
        cfg, rt, opts = parse(argv)
        cfg = local.start(cfg)
        out = Path(opts.out) if opts.out else default_out(cfg)
        man, session, done = open_run(cfg, rt, out, opts.resume, [Path(r) for r in opts.reuse])
    except PriGoError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    console.set_log_file(out / LOG, verbose=opts.verbose)
    todo, n_have = pending(cfg, done)
    if opts.reuse:
        todo, n_have = take_reused(cfg, man, out, [Path(r) for r in opts.reuse], todo, n_have)
    print(header(cfg, rt, man["config_hash"], len(todo), n_have, out), file=sys.stderr)
    if opts.verbose:
        print(json.dumps({"config": man["config"], "runtime": man["runtime"]}, indent=2), file=sys.stderr)
    try:
        return _run(cfg, rt, out, todo, n_have, session, not opts.no_progress)
    finally:
        if session is not None:
            session.close()


def record_episodes(cfg: RunConfig, rt: Runtime, out: Path, todo: List[EpisodeKey], n_done: int, session: Any, bar: bool) -> None:
    """Runs ``todo`` and appends each record to ``out``'s records as it lands; an
    interruption or a fault (KeyboardInterrupt, PriGoError) propagates with every record
    so far kept."""
    progress = Progress(len(todo) + n_done, n_done, bar)
    writer = RecordsWriter(out / RECORDS)
    try:
        for rec in execute(rt, cfg, todo, session=session):
            writer.write(rec)
            progress.update(rec)
    finally:
        progress.close()
        writer.close()


def _run(cfg: RunConfig, rt: Runtime, out: Path, todo: List[EpisodeKey], n_done: int, session: Any, bar: bool) -> int:
    try:
        record_episodes(cfg, rt, out, todo, n_done, session, bar)
    except (KeyboardInterrupt, PriGoError) as e:
        what = "interrupted" if isinstance(e, KeyboardInterrupt) else f"the run stopped: {e}"
        print(f"\n{what}\n{(out / RECORDS).read_text().count(chr(10))} records are kept in {out / RECORDS}; continue with:\n"
              f"  python -m prigo_harness run --resume --out {out} (and the same options)", file=sys.stderr)
        return 130 if isinstance(e, KeyboardInterrupt) else EXIT_FAULT
    seal_records(out)
    print(write_tables(out))
    for line in _core.loss_rise_warnings(str(out / RECORDS), rt.warn_loss_rises):
        print(line, file=sys.stderr)
    from ..report.html import write_report

    if rt.video:  # after the records: replayed in spawned processes, the run path untouched
        from ..report.replay import describe, render_run_videos

        print(f"rendering the first {rt.video} pair(s) of each cell ...", file=sys.stderr)
        t0 = time.perf_counter()
        summaries = render_run_videos(out, rt.video, rt.workers)
        print(describe(summaries), file=sys.stderr)
        print(f"{len(summaries)} videos in {time.perf_counter() - t0:.1f} s ({rt.workers} processes)", file=sys.stderr)
    print(f"records, tables and plots: {out}; report: {write_report(out)}", file=sys.stderr)
    return 0
