"""Benchmark of the full loop (`python -m prigo_harness bench-runner`), written to
``results/bench/runner.md``; every ratio is measured side by side in this one run.

1. env steps per second of the full loop (native FP + PANet + guidance + env) against
   the same env stepped with zero actions, interleaved episode by episode, with native
   and with robosuite stepping;
2. episodes per minute with ``--workers 2`` against ``--workers 1`` on the same episodes;
3. the videos' cost (``run --video``, :mod:`prigo_harness.report`): a pair replayed
   without and with the camera, interleaved, and the pair video composed and encoded;
4. a profile of the loop: where one env step's time goes (:mod:`.loop_profile`);
5. a recorded run's distance from the physics bound: its episodes replayed with a clock
   around the native substeps (:mod:`.physics_bound`).
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import tempfile
import time
from pathlib import Path
from typing import Any, Dict, List, Optional, Tuple

import numpy as np

from .. import envs
from ..cli import command_parser
from ..policies import checkpoints
from ..policies.factory import make_policy
from ..policies.native import NativePredictor
from ..policies.wrapper import PrimitiveGuidanceWrapper
from ..rollout import Transition, rollout
from ..run.config import Runtime, load
from ..run.episodes import EpisodeKey, episode_keys
from ..run.executors import execute
from ..run.worker import Worker
from ..vocabulary import STEPPINGS, Thresholds
from .loop_profile import section_profile
from .physics_bound import section_physics_bound
from .timing import mean_ms


class StepTimer:
    """Times an episode from its first step on (the reset excluded) and counts env steps;
    its methods are :func:`~prigo_harness.rollout.rollout`'s hooks."""

    def __init__(self, env_steps_per_step: Any = None) -> None:
        self.seconds, self.env_steps = 0.0, 0
        self._count = env_steps_per_step or (lambda t: 1)
        self._t0: Optional[float] = None

    def before_step(self, obs: Any, action: Any) -> None:
        if self._t0 is None:
            self._t0 = time.perf_counter()

    def on_step(self, t: Transition) -> None:
        self.env_steps += self._count(t)

    def stop(self) -> None:
        if self._t0 is not None:
            self.seconds += time.perf_counter() - self._t0
        self._t0 = None


def loop_vs_raw(suite: str, policy: str, steps: int, rounds: int, root: Optional[str], stepping: str) -> dict:
    cfg = load("quick", suites=(suite,))
    pol = make_policy(suite, policy, root=root)
    pan = NativePredictor(checkpoints.load_panet(suite, "full", root=root))
    thresholds = Thresholds(*pan.model.thresholds)
    w = PrimitiveGuidanceWrapper(envs.make(suite, 0, step_budget=steps, stepping=stepping), pol, pan,
                                 cfg.guidance_for(policy).build("full", thresholds), thresholds=tuple(thresholds))
    raw = envs.make(suite, 0, step_budget=steps, stepping=stepping)
    zero = np.zeros(7)
    # One wrapper step executes a chunk: count the env steps it took.
    loop = StepTimer(lambda t: len(t.info["labels"]))
    plain = StepTimer()
    for r in range(rounds):
        rollout(w, seed=r, init_state=r, before_step=loop.before_step, on_step=loop.on_step)
        loop.stop()
        rollout(raw, lambda obs: zero, seed=r, init_state=r, before_step=plain.before_step, on_step=plain.on_step)
        plain.stop()
    return {"loop_sps": loop.env_steps / loop.seconds, "raw_sps": plain.env_steps / plain.seconds}


def workers(suite: str, policy: str, n_episodes: int, steps: int, rounds: int, root: Optional[str]) -> dict:
    """The same episodes with ``--workers 1`` and ``--workers 2``, in ``rounds`` rounds that
    alternate which goes first (1-2, 2-1, ...): this machine's speed drifts by tens of per cent
    within a minute (other guests on the host), and one block per setting measured the
    drift as often as the setting (serial / pooled 0.65 to 1.47 in five runs of one day)."""
    from ..report.replay import differences

    cfg = load("quick", suites=(suite,), policies=(policy,), n_init_states=5, step_budget=steps)
    keys = episode_keys(cfg)[:n_episodes]
    parts = [keys[i::rounds] for i in range(rounds)]
    wall = {1: 0.0, 2: 0.0}
    ms: Dict[int, List[float]] = {1: [], 2: []}
    ratios: List[float] = []
    differ = 0
    for r, part in enumerate(p for p in parts if p):
        got: Dict[int, Dict[Any, dict]] = {}
        for w in ((1, 2) if r % 2 == 0 else (2, 1)):
            t = time.perf_counter()
            recs = list(execute(Runtime(workers=w, executor="process", checkpoints=root), cfg, part))
            wall[w] += time.perf_counter() - t
            assert len(recs) == len(part)
            got[w] = {EpisodeKey.of(x): x for x in recs}
            ms[w] += [x["sample_ms"] for x in recs]  # each episode's mean per chunk, PANet included
        ratios.append(float(np.median([x["sample_ms"] for x in got[1].values()])
                            / np.median([x["sample_ms"] for x in got[2].values()])))
        differ += sum(bool(differences(got[1][key], got[2][key])) for key in got[1])
    return {"episodes": len(keys), "rounds": len(ratios), "w1_s": wall[1], "w2_s": wall[2],
            "w1_chunk_ms": float(np.median(ms[1])), "w2_chunk_ms": float(np.median(ms[2])),
            "ratios": ratios, "differ": differ}


def chunk_ms(suite: str, policy: str, root: Optional[str], n: int = 100) -> float:
    """Milliseconds per chunk of ``policy`` at B = 1 on one fixed observation, after a warm-up:
    the network alone, without the env evicting its weights between chunks."""
    env = envs.make(suite, 0, step_budget=10)
    obs, info = env.reset(seed=0, options={"init_state": 0})
    pol = make_policy(suite, policy, root=root)
    pol.reset(obs)
    noise = np.random.default_rng(0).standard_normal((16, 7))
    chunk = lambda: pol.sample_chunk(obs, info["instruction"], noise, seed=0)  # noqa: E731
    mean_ms(chunk, 10)  # warm-up
    try:
        return mean_ms(chunk, n)
    finally:
        env.close()


def _chunk_ms_child(q: Any, suite: str, policy: str, root: Optional[str]) -> None:
    q.put(chunk_ms(suite, policy, root))


def chunk_here_and_spawned(suite: str, policy: str, rounds: int, root: Optional[str]) -> List[Tuple[float, float]]:
    """Per round, :func:`chunk_ms` in this process over the same in a freshly spawned one
    (how the pool starts its workers): the process alone, without the loop around it."""
    ctx = mp.get_context("spawn")
    out = []
    for _ in range(rounds):
        here = chunk_ms(suite, policy, root)
        q = ctx.Queue()
        child = ctx.Process(target=_chunk_ms_child, args=(q, suite, policy, root))
        child.start()
        there = q.get(timeout=600)
        child.join()
        out.append((here, there))
    return out


def render_cost(suite: str, policy: str, pairs: int, steps: int, root: Optional[str]) -> dict:
    """Seconds and env steps of ``pairs`` pairs (nopg, pg) replayed by the run's Worker
    without and with a :class:`~prigo_harness.report.frames.FrameTap` (interleaved, each
    after one untimed warm-up), and of composing + encoding their pair videos."""
    from ..report.frames import FrameTap
    from ..report.pair_video import Arm, write_pair_video
    from ..report.replay import differences

    cfg = load("quick", suites=(suite,), policies=(policy,), n_init_states=pairs, step_budget=steps)
    keys = episode_keys(cfg)
    worker = Worker(cfg, root)
    taps: List[FrameTap] = []

    def tap(env: Any) -> FrameTap:
        taps.append(FrameTap(env))
        return taps[-1]

    worker.run(keys[0])  # warm-up: models, env
    worker.run(keys[1], tap=tap)  # and the GL context
    taps.pop().close()
    out = {"plain_s": 0.0, "camera_s": 0.0, "encode_s": 0.0, "steps": 0, "frames": 0, "differ": 0}
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(0, 2 * pairs, 2):
            arms = []
            for key in keys[i: i + 2]:
                t = time.perf_counter()
                plain = worker.run(key)
                out["plain_s"] += time.perf_counter() - t
                t = time.perf_counter()
                filmed = worker.run(key, tap=tap)
                out["camera_s"] += time.perf_counter() - t
                out["steps"] += filmed["steps"]
                out["differ"] += bool(differences(plain, filmed))
                arms.append(Arm(taps[-1], filmed))
            t = time.perf_counter()
            out["frames"] += write_pair_video(Path(tmp) / f"{i}.mp4", arms)["frames"]
            out["encode_s"] += time.perf_counter() - t
            for a in arms:
                a.frames.close()
    worker.close()
    return out


def section_loop(a: argparse.Namespace) -> List[str]:
    lrs = {st: loop_vs_raw(a.suite, a.policy, a.steps, a.rounds, a.checkpoints, st) for st in STEPPINGS}
    return [
        f"## 1. Full loop vs raw env ({a.suite} task 0, {a.rounds} episodes of {a.steps} steps each, interleaved)",
        "",
        "| env stepping | full loop (steps/s) | zero actions (steps/s) | ratio |",
        "|---|---|---|---|",
        *(f"| {st} | {lr['loop_sps']:.1f} | {lr['raw_sps']:.1f} | {lr['loop_sps'] / lr['raw_sps']:.2f} |" for st, lr in lrs.items()),
        "",
        "The ratio is the loop's distance from the physics bound: with native stepping the env is several",
        "times faster than with robosuite's, so the networks' share shows there; section 4 says where the",
        "full loop's time goes.",
    ]


def section_workers(a: argparse.Namespace) -> List[str]:
    wk = workers(a.suite, a.policy, a.episodes, a.steps, a.rounds, a.checkpoints)
    rs = sorted(wk["ratios"])
    pairs = chunk_here_and_spawned(a.suite, a.policy, a.rounds, a.checkpoints)
    iso = sorted(h / t for h, t in pairs)
    return [
        f"## 2. Process pool: {wk['episodes']} episodes (both arms), --workers 2 vs 1, in {wk['rounds']} interleaved rounds",
        "",
        "`--workers 1` runs the episodes in this process, `--workers 2` in a pool of two spawned workers,",
        "round by round on the same episodes, the order alternating (1-2, 2-1, ...) because this machine's",
        "speed drifts within a minute. The chunk columns are the median over the records of each episode's",
        "mean sampling time per chunk (PANet's prediction included on the guided arm): the core runs every",
        "forward pass on one thread in both (`nn/threads.rs`), so they should agree. The last column is the",
        "median of the rounds' serial / pooled ratios and their range.",
        "",
        "| workers 1 (s) | workers 2 (s) | speed-up | chunk, workers 1 (ms) | chunk, workers 2 (ms) | serial / pooled chunk, per round |",
        "|---|---|---|---|---|---|",
        f"| {wk['w1_s']:.1f} | {wk['w2_s']:.1f} | {wk['w1_s'] / wk['w2_s']:.2f}x | {wk['w1_chunk_ms']:.2f} | "
        f"{wk['w2_chunk_ms']:.2f} | {float(np.median(rs)):.2f} ({rs[0]:.2f}-{rs[-1]:.2f}) |",
        "",
        f"Records that differ between the two settings (timings aside): {wk['differ']} of {wk['episodes']}.",
        "",
        "The network alone, without the loop: a chunk at B = 1 on one observation (100 after a warm-up),",
        f"timed in this process and in a freshly spawned one (as the pool starts its workers), {len(iso)} rounds:",
        f"{float(np.median([h for h, _ in pairs])):.2f} against {float(np.median([t for _, t in pairs])):.2f} ms, serial / spawned "
        f"{float(np.median(iso)):.2f} (range {iso[0]:.2f}-{iso[-1]:.2f}).",
        "Each round of the table starts a fresh pool (its workers load the checkpoints), so the pool's",
        "wall time includes its start-up once per round.",
    ]


def section_video(a: argparse.Namespace) -> List[str]:
    os.environ.setdefault("MUJOCO_GL", "egl")  # robosuite's offscreen context; no display needed
    rc = render_cost(a.suite, a.policy, a.video_pairs, a.steps, a.checkpoints)

    def ms(seconds: float, n: int) -> float:
        return 1e3 * seconds / max(1, n)

    return [
        f"## 3. Videos: {a.video_pairs} pairs (nopg, pg) replayed without and with the camera, interleaved",
        "",
        f"{rc['steps']} env steps per variant; the camera is robosuite's offscreen EGL context on the env's own",
        "simulator (agentview, 256 x 256, no shadows, reflections or multisampling; Mesa's software",
        "rasterizer here, no GPU); the pair videos are composed (two panels, strips, legend: 512 x 352) and",
        f"encoded by imageio-ffmpeg's libx264. Replays whose record differs from the camera-less run of the same key: {rc['differ']}.",
        "",
        "| replay (ms/step) | replay + camera (ms/step) | rendering (ms/step) | compose + encode (ms/frame) | video total / replay |",
        "|---|---|---|---|---|",
        f"| {ms(rc['plain_s'], rc['steps']):.1f} | {ms(rc['camera_s'], rc['steps']):.1f} | "
        f"{ms(rc['camera_s'] - rc['plain_s'], rc['steps']):.1f} | {ms(rc['encode_s'], rc['frames']):.1f} | "
        f"{(rc['camera_s'] + rc['encode_s']) / rc['plain_s']:.2f}x |",
    ]


SECTIONS = {"1": section_loop, "2": section_workers, "3": section_video, "4": section_profile, "5": section_physics_bound}


def merge(old: str, fresh: Dict[str, str]) -> List[str]:
    """The sections of ``old`` (a previous runner.md) with those in ``fresh`` replaced."""
    kept = {}
    head, *parts = old.split("\n## ")
    # A file of the one-command format: its command line goes into each of its sections.
    command = next((line for line in head.splitlines() if line.startswith("Command: ")), None)
    for part in parts:
        heading, _, rest = part.rstrip("\n").partition("\n")
        if command and "`python -m prigo_harness" not in rest:
            rest = f"\n{command}\n{rest}"
        kept[heading.split(".", 1)[0]] = f"## {heading}\n{rest}"
    kept.update(fresh)
    return [kept[k] for k in sorted(kept)]


def main(argv: Optional[List[str]] = None) -> int:
    p = command_parser("bench-runner", __doc__.splitlines()[0])
    p.add_argument("--suite", default="libero_goal")
    p.add_argument("--policy", default="fp")
    p.add_argument("--steps", type=int, default=160, help="step budget of each benchmark episode")
    p.add_argument("--rounds", type=int, default=4)
    p.add_argument("--episodes", type=int, default=8)
    p.add_argument("--video-pairs", type=int, default=2, help="pairs replayed with and without the camera (section 3)")
    p.add_argument("--sections", default="1,2,3,4", help="sections to measure (others are kept from --out as they were)")
    p.add_argument("--bound-run", default="results/paper/table1", help="recorded run whose episodes section 5 replays")
    p.add_argument("--bound-tasks", default="0,5", help="tasks of each suite section 5 replays (at the run's first init state)")
    p.add_argument("--checkpoints")
    p.add_argument("--out", default="results/bench/runner.md")
    a = p.parse_args(argv)
    chosen = [x.strip() for x in a.sections.split(",") if x.strip()]
    bad = [x for x in chosen if x not in SECTIONS]
    if bad or not chosen:
        p.error(f"--sections: choose from {', '.join(SECTIONS)}, got {a.sections!r}")
    out = Path(a.out)
    fresh = {}
    for k in chosen:
        t0 = time.perf_counter()
        lines = SECTIONS[k](a)
        load = os.getloadavg()[0]
        cmd = (f"python -m prigo_harness bench-runner --suite {a.suite} --policy {a.policy} --episodes {a.episodes} "
               f"--steps {a.steps} --rounds {a.rounds} --video-pairs {a.video_pairs} --sections {k}"
               + (f" --bound-run {a.bound_run} --bound-tasks {a.bound_tasks}" if k == "5" else ""))
        fresh[k] = "\n".join([lines[0], "", f"`{cmd}` ({time.strftime('%Y-%m-%d')}, {os.cpu_count()} cores, "
                                            f"load average {load:.1f} at the end; {time.perf_counter() - t0:.0f} s).", *lines[1:]])
    sections = merge(out.read_text() if out.exists() else "", fresh)
    text = "\n".join(["# Runner benchmark", "", "Each section: the command that measured it, side by side in that one run.", "",
                      "\n\n".join(sections), ""])
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text)
    print(text)
    return 0
