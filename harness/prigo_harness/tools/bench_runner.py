"""Benchmark of the full loop (`python -m prigo_harness bench-runner`), written to
``results/bench/runner.md``; every ratio is measured side by side in this one run.

1. env steps per second of the full loop (native FP + PANet + guidance + env) against
   the same env stepped with zero actions, interleaved episode by episode, with native
   and with robosuite stepping;
2. episodes per minute with ``--workers 2`` against ``--workers 1`` on the same episodes.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path
from typing import List, Optional

import gymnasium as gym
import numpy as np

import prigo_harness.envs  # noqa: F401  (registers the ids)
from ..policies import checkpoints
from ..envs import env_id
from ..run.worker import guidance_for
from ..run.executors import execute
from ..policies.native import NativeChunkPolicy, NativePredictor
from ..run.config import episodes, resolve
from ..policies.wrapper import PrimitiveGuidanceWrapper


def loop_vs_raw(suite: str, policy: str, steps: int, rounds: int, root: Optional[str], stepping: str) -> dict:
    cfg = resolve("quick", {"suites": [suite]})
    pol = NativeChunkPolicy(checkpoints.load_policy(suite, policy, root=root))
    pan = NativePredictor(checkpoints.load_panet(suite, "full", root=root))
    g = guidance_for(cfg, "full", tuple(pan.model.thresholds))
    env = gym.make(env_id(suite), task=0, step_budget=steps, stepping=stepping)
    w = PrimitiveGuidanceWrapper(env, pol, pan, g, thresholds=tuple(pan.model.thresholds))
    raw = gym.make(env_id(suite), task=0, step_budget=steps, stepping=stepping)
    zero = np.zeros(7)
    t_loop = t_raw = 0.0
    n_loop = n_raw = 0
    for r in range(rounds):
        w.reset(seed=r, options={"init_state": r})
        t = time.perf_counter()
        done = False
        while not done:
            _, _, term, trunc, info = w.step(None)
            n_loop += len(info["labels"])
            done = term or trunc
        t_loop += time.perf_counter() - t
        raw.reset(seed=r, options={"init_state": r})
        t = time.perf_counter()
        done = False
        while not done:
            _, _, term, trunc, _ = raw.step(zero)
            n_raw += 1
            done = term or trunc
        t_raw += time.perf_counter() - t
    return {"loop_sps": n_loop / t_loop, "raw_sps": n_raw / t_raw}


def workers(suite: str, policy: str, n_episodes: int, steps: int, root: Optional[str]) -> dict:
    cfg = resolve("quick", {"suites": [suite], "policies": [policy], "init_states": 5, "step_budget": steps})
    keys = episodes(cfg)[:n_episodes]
    out = {}
    for w in (1, 2):
        t = time.perf_counter()
        recs = list(execute("process", cfg, keys, w, root))
        out[w] = time.perf_counter() - t
        assert len(recs) == len(keys)
    return {"episodes": len(keys), "w1_s": out[1], "w2_s": out[2]}


def main(argv: Optional[List[str]] = None) -> int:
    p = argparse.ArgumentParser(prog="python -m prigo_harness bench-runner", description=__doc__.splitlines()[0])
    p.add_argument("--suite", default="libero_goal")
    p.add_argument("--policy", default="fp")
    p.add_argument("--steps", type=int, default=160, help="step budget of each benchmark episode")
    p.add_argument("--rounds", type=int, default=4)
    p.add_argument("--episodes", type=int, default=8)
    p.add_argument("--checkpoints")
    p.add_argument("--out", default="results/bench/runner.md")
    a = p.parse_args(argv)
    t0 = time.perf_counter()
    lrs = {st: loop_vs_raw(a.suite, a.policy, a.steps, a.rounds, a.checkpoints, st) for st in ("native", "robosuite")}
    wk = workers(a.suite, a.policy, a.episodes, a.steps, a.checkpoints)
    text = "\n".join(
        [
            "# Runner benchmark",
            "",
            f"Command: `python -m prigo_harness bench-runner --suite {a.suite} --policy {a.policy} --episodes {a.episodes} --steps {a.steps}` "
            f"({time.strftime('%Y-%m-%d')}, {os.cpu_count()} cores; {time.perf_counter() - t0:.0f} s).",
            "",
            f"## 1. Full loop vs raw env ({a.suite} task 0, {a.rounds} episodes of {a.steps} steps each, interleaved)",
            "",
            "| env stepping | full loop (steps/s) | zero actions (steps/s) | ratio |",
            "|---|---|---|---|",
            *(f"| {st} | {lr['loop_sps']:.1f} | {lr['raw_sps']:.1f} | {lr['loop_sps'] / lr['raw_sps']:.2f} |" for st, lr in lrs.items()),
            "",
            "With native stepping the env is several times faster, so the policy's sampling (10 U-Net",
            "evaluations per chunk of 8 steps) takes the larger share of the loop.",
            "",
            f"## 2. Process pool: {wk['episodes']} episodes (both arms), --workers 2 vs 1",
            "",
            "| workers 1 (s) | workers 2 (s) | speed-up |",
            "|---|---|---|",
            f"| {wk['w1_s']:.1f} | {wk['w2_s']:.1f} | {wk['w1_s'] / wk['w2_s']:.2f}x |",
            "",
        ]
    )
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    Path(a.out).write_text(text)
    print(text)
    return 0
