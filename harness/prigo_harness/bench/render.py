"""What camera observations cost: env steps per second state-only against the same env
with one and two cameras at several image sizes, written to ``results/bench/render.md``.

Usage:
    python -m prigo_harness bench-render [--suite libero_goal] [--sizes 84,128,224]
        [--steps 40] [--rounds 3] [--out results/bench/render.md]

Every configuration steps the same seeded random actions from init state 0 of task 0,
interleaved round by round in one process (machine load affects them alike); the rate
is the median over rounds and the cost per camera is the extra time per step over the
state-only env, divided by the cameras. The images are rendered as the policies get
them (``envs/cameras.py``: robosuite's offscreen context with its own settings) by the
GL this machine has (``MUJOCO_GL``; software EGL here).
"""

from __future__ import annotations

import os
import platform
import statistics
import time
from pathlib import Path
from typing import Any, Dict, List, Optional, Tuple

import numpy as np

from ..cli import command_parser
from ..envs.cameras import CAMERAS


def make(suite: str, cameras: Tuple[str, ...], size: int) -> Any:
    from .. import envs

    return envs.make(suite, 0, step_budget=10**9, cameras=cameras, image_size=size)


def steps_per_s(env: Any, actions: np.ndarray) -> float:
    env.reset(seed=0, options={"init_state": 0})
    t = time.perf_counter()
    for a in actions:
        env.step(a)
    return len(actions) / (time.perf_counter() - t)


def measure(suite: str, sizes: List[int], steps: int, rounds: int) -> Dict[Tuple[int, int], float]:
    """(cameras, size) -> median steps/s; (0, 0) is the state-only env."""
    actions = np.random.default_rng(0).uniform(-1, 1, size=(steps, 7))
    configs = [(0, 0)] + [(n, s) for s in sizes for n in (1, 2)]
    env_of = {c: make(suite, tuple(CAMERAS)[: c[0]], c[1] or 128) for c in configs}
    rates: Dict[Tuple[int, int], List[float]] = {c: [] for c in configs}
    for _ in range(rounds):
        for c in configs:
            rates[c].append(steps_per_s(env_of[c], actions))
    for e in env_of.values():
        e.close()
    return {c: statistics.median(v) for c, v in rates.items()}


def markdown(suite: str, rates: Dict[Tuple[int, int], float], steps: int, rounds: int, cmd: str) -> str:
    base = rates[(0, 0)]
    lines = [
        "# Camera observations: cost per env step", "",
        f"`{cmd}` on {platform.processor() or platform.machine()} ({os.cpu_count()} cores), MUJOCO_GL="
        f"{os.environ.get('MUJOCO_GL', 'unset (robosuite picks EGL)')}; {suite} task 0, {steps} random actions from init "
        f"state 0, median of {rounds} interleaved rounds. Cameras: 1 = agentview, 2 = agentview + wrist.", "",
        "| cameras | image size | env steps/s | vs state-only | ms per step | extra ms per camera |",
        "|---|---|---|---|---|---|",
        f"| none (state only) | - | {base:.1f} | 1.00 | {1000 / base:.1f} | - |",
    ]
    for (n, s), r in rates.items():
        if n == 0:
            continue
        extra = (1000 / r - 1000 / base) / n
        lines.append(f"| {n} | {s} | {r:.1f} | {r / base:.2f} | {1000 / r:.1f} | {extra:.1f} |")
    lines += ["", "A state-only run renders nothing (no camera, no GL context): its rate is the first row's. "
              "The cost is the renderer's: robosuite's offscreen context with its own shadows and multisampling, "
              "as LIBERO's images are made, on this machine's software GL; a GPU's EGL was not measured here."]
    return "\n".join(lines) + "\n"


def main(argv: Optional[List[str]] = None) -> int:
    p = command_parser("bench-render", __doc__.split("\n\n")[0])
    p.add_argument("--suite", default="libero_goal")
    p.add_argument("--sizes", default="84,128,224")
    p.add_argument("--steps", type=int, default=40)
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--out", type=Path, default=Path("results/bench/render.md"))
    a = p.parse_args(argv)
    sizes = [int(s) for s in a.sizes.split(",") if s]
    t0 = time.perf_counter()
    rates = measure(a.suite, sizes, a.steps, a.rounds)
    cmd = f"python -m prigo_harness bench-render --suite {a.suite} --sizes {a.sizes} --steps {a.steps} --rounds {a.rounds}"
    text = markdown(a.suite, rates, a.steps, a.rounds, cmd)
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(text)
    print(text)
    print(f"{time.perf_counter() - t0:.0f} s; wrote {a.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
