"""Recorded episodes replayed from their keys with a camera on, and rendered as videos.

An episode is a function of its key: the init state, the env seed and every chunk's
initial noise follow from it (:class:`~prigo_harness.run.episodes.EpisodeKey`), and the
networks run single-threaded. A replay therefore runs the run's own
:class:`~prigo_harness.run.worker.Worker` on the key, with a
:class:`~prigo_harness.report.frames.FrameTap` around the env, and compares the record
it gets with the recorded one, timings aside: a difference is reported beside the video
(``mismatch``), never hidden.

- ``run --video N`` calls :func:`render_run_videos` after the run's tables: the first N
  pairs of each cell (:func:`~prigo_harness.report.paired.first_pairs`), rendered by
  spawned processes (``--workers`` of them), so the run's own processes never create a
  renderer;
- ``python -m prigo_harness replay RUN --episode KEY`` re-renders one episode (beside its
  unguided twin when KEY is a guided arm whose twin is recorded) without the rest.

Each video's summary goes into ``report/videos.json``, which the HTML report reads.
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence

from ..cli import command_parser
from ..errors import ConfigError, PriGoError, RecordsError
from ..run.config import RunConfig, build
from ..run.episodes import EpisodeKey
from ..run.records import MANIFEST, read_run_records
from .frames import FrameTap
from .paired import first_pairs, paired_cells
from .pair_video import Arm, video_name, write_pair_video
from .video_index import REPORT_DIR, VIDEO_DIR, update_index

#: Record fields that are wall-clock measurements, not outcomes of the episode.
TIMING_FIELDS = ("wall_s", "sample_ms")


def differences(recorded: Dict[str, Any], replayed: Dict[str, Any]) -> List[str]:
    """The fields (timings aside) in which a replayed record differs from the recorded one."""
    names = (set(recorded) | set(replayed)) - set(TIMING_FIELDS)
    return sorted(n for n in names if recorded.get(n) != replayed.get(n))


def load_run(run: Path) -> tuple:
    """(config, checkpoint folder, records by key) of a run folder; RecordsError if it is none."""
    if not (run / MANIFEST).exists():
        raise RecordsError(f"{run} is not a run folder (no {MANIFEST})")
    man = json.loads((run / MANIFEST).read_text())
    cfg = build(RunConfig, man["config"], "")
    records = {EpisodeKey.of(r): r for r in read_run_records(run)}  # plain or gzipped (results/ ships both)
    return cfg, man.get("runtime", {}).get("checkpoints"), records


class Replayer:
    """One process's worker, replaying keys of one run with the camera on."""

    def __init__(self, run: Path) -> None:
        from ..run.worker import Worker, one_thread_per_worker

        one_thread_per_worker()  # as in the run's workers: the same single-threaded networks
        self.run_dir = run
        self.cfg, checkpoints, self.records = load_run(run)
        self.worker = Worker(self.cfg, checkpoints)

    def replay(self, key: EpisodeKey) -> tuple:
        """(replayed record, its FrameTap)."""
        taps: List[FrameTap] = []

        def tap(env: Any) -> FrameTap:
            taps.append(FrameTap(env))
            return taps[-1]

        rec = self.worker.run(key, tap=tap)
        if not taps:  # the episode failed before its env was stepped (e.g. a missing checkpoint)
            raise PriGoError(f"replay of {key.slug()} failed before its first step: {rec.get('error', {}).get('message')}")
        return rec, taps[0]

    def render(self, keys: Sequence[EpisodeKey]) -> Dict[str, Any]:
        """Replays ``keys`` (unguided twin first) into one video; its summary."""
        t0 = time.perf_counter()
        arms, mismatch, steps = [], {}, 0
        try:
            for key in keys:
                if key not in self.records:
                    raise ConfigError(f"{self.run_dir} has no record of episode {key.slug()}")
                rec, frames = self.replay(key)
                diff = differences(self.records[key], rec)
                if diff:
                    mismatch[key.slug()] = diff
                arms.append(Arm(frames, rec))
                steps += frames.count - 1
            t_replay = time.perf_counter() - t0
            name = video_name(keys)
            out = self.run_dir / REPORT_DIR / VIDEO_DIR / name
            info = write_pair_video(out, arms)
        finally:
            for a in arms:
                a.frames.close()
        return {
            "video": f"{VIDEO_DIR}/{name}", "keys": [k.slug() for k in keys], "mismatch": mismatch,
            "steps": steps, "replay_s": round(t_replay, 3), "total_s": round(time.perf_counter() - t0, 3), **info,
        }

    def close(self) -> None:
        self.worker.close()


# ------------------------------------------------------------ spawned renderers
_REPLAYER: Optional[Replayer] = None


def _init(run: str) -> None:
    global _REPLAYER
    _REPLAYER = Replayer(Path(run))


def _render(slugs: List[str]) -> Dict[str, Any]:
    assert _REPLAYER is not None, "_init did not run"
    keys = [EpisodeKey.parse(s) for s in slugs]
    try:
        return _REPLAYER.render(keys)
    except Exception as e:  # one video's failure is reported, the others go on
        return {"keys": slugs, "error": f"{type(e).__name__}: {e}"}


def render_environment() -> None:
    """Offscreen EGL for the renderers (inherited by the spawned processes); a
    MUJOCO_GL the user chose is kept."""
    os.environ.setdefault("MUJOCO_GL", "egl")


def render_run_videos(run: Path, n: int, workers: int) -> List[Dict[str, Any]]:
    """Renders the first ``n`` pairs of each cell of the run in ``run`` with ``workers``
    spawned processes; writes ``report/videos.json``; returns the summaries."""
    _, _, records = load_run(run)
    pairs = first_pairs(paired_cells(list(records.values())), n)
    if not pairs:
        return []
    render_environment()
    summaries: List[Dict[str, Any]] = []
    from ..run.worker import spawned_pool

    with spawned_pool(min(workers, len(pairs)), initializer=_init, initargs=(str(run),)) as pool:
        futures = [(p, pool.submit(_render, [k.slug() for k in p.keys])) for p in pairs]
        for p, f in futures:
            try:
                summaries.append(f.result())
            except Exception as e:  # a renderer process died (e.g. a broken GL driver)
                summaries.append({"keys": [k.slug() for k in p.keys], "error": f"{type(e).__name__}: {e}"})
    update_index(run, summaries)
    return summaries


def describe(summaries: List[Dict[str, Any]]) -> str:
    """One console line per video (and why one is missing or differs from its record)."""
    lines = []
    for s in summaries:
        if "error" in s:
            lines.append(f"video of {' vs '.join(s['keys'])}: not rendered ({s['error']})")
            continue
        note = "" if not s["mismatch"] else f"; REPLAY DIFFERS from the record in {s['mismatch']}"
        lines.append(f"{s['video']}: {s['frames']} frames, {s['steps']} steps replayed in {s['total_s']:.1f} s{note}")
    return "\n".join(lines)


def main(argv: Optional[List[str]] = None) -> int:
    """`python -m prigo_harness replay RUN --episode KEY`."""
    p = command_parser("replay", "Re-render one recorded episode from its key (beside its unguided twin for a guided arm).")
    p.add_argument("run", help="run folder (manifest.json, records.jsonl)")
    p.add_argument("--episode", required=True, metavar="KEY", help="episode key, e.g. libero_goal-t0-i1-s0-fp-pg-full (the report lists them)")
    p.add_argument("--single", action="store_true", help="the episode alone, without its twin")
    a = p.parse_args(argv)
    run = Path(a.run)
    try:
        key = EpisodeKey.parse(a.episode)
        render_environment()
        replayer = Replayer(run)
        if key not in replayer.records:
            raise ConfigError(f"{run} has no record of episode {key.slug()}")
        twin = EpisodeKey(key.suite, key.task, key.init_state, key.seed, key.policy, "nopg", "full", key.chain)
        keys = [twin, key] if key.arm != "nopg" and not a.single and twin in replayer.records else [key]
        summary = replayer.render(keys)
        replayer.close()
    except PriGoError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    update_index(run, [summary])
    from .html import write_report

    write_report(run)
    print(describe([summary]))
    return 1 if summary["mismatch"] else 0
