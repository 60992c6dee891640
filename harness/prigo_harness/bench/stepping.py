"""Benchmark of native vs robosuite stepping (`python -m prigo_harness bench-stepping`),
written to ``results/bench/stepping.md``. Everything is measured side by side in one
run, round by round interleaved, on the same seeded random actions:

- robosuite's env step (``SceneEnv.step``: control, 25 substeps, observables) with
  robosuite's Python controller and with the native one;
- the same through the suite's Gymnasium env (``SuiteEnv.step``: plus action checks,
  success predicates and the observation dict);
- the oracle's look-ahead step (``SceneEnv.step_unobserved``: the native step without
  observables or observation);
- the MuJoCo-only bound: 25 x ``mj_step`` with the torques held fixed, no controller.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any, List, Optional

import mujoco
import numpy as np

from ..cli import command_parser
from ..vocabulary import SUITES
from ..tools.verify_stepping import maker, scene


def _timed(step: Any, actions: np.ndarray) -> float:
    t = time.perf_counter()
    for a in actions:
        step(a)
    return time.perf_counter() - t


def bench_suite(suite: str, steps: int, rounds: int) -> dict:
    make = maker(suite)
    envs = {k: make(k, 0) for k in ("robosuite", "native")}
    totals = {k: 0.0 for k in ("scene_robosuite", "scene_native", "gym_robosuite", "gym_native", "lookahead", "mujoco")}
    rng = np.random.default_rng(0)
    for r in range(rounds):
        actions = rng.uniform(-1, 1, (steps, 7))
        # Fixed action sequences, not episodes: the rate of the step itself is measured,
        # SuiteEnv.step without the Gymnasium wrappers that envs.make adds.
        for k, env in envs.items():
            env.reset(seed=r, options={"init_state": r})
            totals[f"scene_{k}"] += _timed(scene(env).step, actions)
            env.reset(seed=r, options={"init_state": r})
            totals[f"gym_{k}"] += _timed(env.unwrapped.step, actions)
        envs["native"].reset(seed=r, options={"init_state": r})
        totals["lookahead"] += _timed(scene(envs["native"]).step_unobserved, actions)
        env = envs["robosuite"]
        env.reset(seed=r, options={"init_state": r})
        sim = scene(env)
        m, d = sim.sim.model._model, sim.sim.data._data
        n_sub = int(sim.control_timestep / sim.model_timestep)
        d.ctrl[:] = 0.0
        t = time.perf_counter()
        for _ in range(steps):
            for _ in range(n_sub):
                mujoco.mj_step(m, d)
        totals["mujoco"] += time.perf_counter() - t
    for env in envs.values():
        env.close()
    n = steps * rounds
    rate = {k: n / v for k, v in totals.items()}
    return {"suite": suite, "steps": n, **{f"{k}_steps_s": v for k, v in rate.items()}}


def report(rows: List[dict], cmd: str) -> str:
    lines = ["# Env stepping: native vs robosuite", "",
             f"`{cmd}` on this machine (one process, one thread; every figure in a row measured in the same",
             "run, interleaved round by round on the same random actions). Steps are 20 Hz control steps",
             "(25 physics substeps). Goals: native >= 3x robosuite, and >= 80% of the MuJoCo-only bound.", "",
             "| suite | steps | robosuite env step/s | native env step/s | native / robosuite | MuJoCo-only bound step/s | native / bound | gym robosuite step/s | gym native step/s | gym native / robosuite | look-ahead step/s | look-ahead / native env step |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        rs, nat, mj = r["scene_robosuite_steps_s"], r["scene_native_steps_s"], r["mujoco_steps_s"]
        gr, gn = r["gym_robosuite_steps_s"], r["gym_native_steps_s"]
        lines.append(f"| {r['suite']} | {r['steps']} | {rs:.0f} | {nat:.0f} | {nat / rs:.2f}x | {mj:.0f} | {100 * nat / mj:.0f}% | "
                     f"{gr:.0f} | {gn:.0f} | {gn / gr:.2f}x | {r['lookahead_steps_s']:.0f} | {r['lookahead_steps_s'] / nat:.2f}x |")
    lines += ["", "env step = robosuite's `step` (`SceneEnv.step`): control, substeps, observables, `_post_action`;",
              "gym step = the suite's `SuiteEnv.step`, which adds the action checks, the success predicates and",
              "the observation dict (the same Python for both steppings); look-ahead step = `SceneEnv.step_unobserved`,",
              "the oracle's: the native step's physics in one run of the substeps, without observables or observation.", ""]
    return "\n".join(lines)


def main(argv: Optional[List[str]] = None) -> int:
    ap = command_parser("bench-stepping", __doc__.split("\n\n")[0])
    ap.add_argument("--suites", nargs="*", default=list(SUITES), choices=SUITES)
    ap.add_argument("--steps", type=int, default=100, help="steps per round")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--out", type=Path, default=Path("results") / "bench" / "stepping.md")
    a = ap.parse_args(argv)
    rows = []
    for suite in a.suites:
        rows.append(bench_suite(suite, a.steps, a.rounds))
        print(rows[-1], flush=True)
    cmd = f"python -m prigo_harness bench-stepping --steps {a.steps} --rounds {a.rounds}"
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(report(rows, cmd))
    print(a.out.read_text())
    return 0
