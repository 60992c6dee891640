"""The Meta-World rows of results/bench/envs.md: env steps/s of each Meta-World task
through the harness's Gymnasium env (``envs.make``: Gymnasium's wrappers, the typed
action checks, the info) against Meta-World's own env class stepped directly, in one
process and interleaved round by round, so machine load affects both alike.

Run by ``python -m prigo_harness bench-envs`` (after the robosuite rows), or alone:
``python -m prigo_harness bench-envs --only-metaworld`` (replaces only this section).

Example:
    >>> rows = measure("metaworld_mt10", ["reach-v3"], steps=50, rounds=1)
    >>> rows[0][0], rows[0][1] > 0 and rows[0][2] > 0
    ('reach-v3', True)
"""

from __future__ import annotations

import statistics
import time
from typing import Any, Callable, List, Sequence, Tuple

import numpy as np

SECTION = "## Meta-World: our Gymnasium env vs Meta-World's env"


def _rate(step: Callable[[np.ndarray], Any], actions: np.ndarray) -> float:
    t = time.perf_counter()
    for a in actions:
        step(a)
    return len(actions) / (time.perf_counter() - t)


def measure(suite: str, tasks: Sequence[str], steps: int, rounds: int) -> List[Tuple[str, float, float]]:
    """(task, ours steps/s, Meta-World's steps/s), medians over ``rounds``, init state 0."""
    from metaworld.env_dict import ALL_V3_ENVIRONMENTS

    from .. import envs
    from ..kinds.metaworld.tasks import metaworld_task, variation

    # Small random actions from a fixed seed; Meta-World's episodes are 500 steps at most.
    actions = np.random.default_rng(0).uniform(-0.3, 0.3, size=(min(steps, 500), 4))
    rows = []
    for task in tasks:
        ours = envs.make(suite, task=task)
        direct = ALL_V3_ENVIRONMENTS[task]()
        direct.set_task(metaworld_task(task, variation(suite, task, 0)))
        r_ours, r_direct = [], []
        for k in range(rounds + 1):  # round 0 warms both up
            ours.reset(options={"init_state": 0})
            a = _rate(ours.step, actions)
            direct.reset()
            b = _rate(direct.step, actions)
            if k:
                r_ours.append(a)
                r_direct.append(b)
        rows.append((task, statistics.median(r_ours), statistics.median(r_direct)))
        ours.close()
        direct.close()
    return rows


def section(suite: str, steps: int, rounds: int) -> List[str]:
    """The Markdown section of the Meta-World rows."""
    from ..envs.spec import load_suite

    tasks = [t.name for t in load_suite(suite).tasks]
    rows = measure(suite, tasks, steps, rounds)
    ratios = [a / b for _, a, b in rows]
    lines = [
        SECTION,
        "",
        f"{suite}, init state 0, {min(steps, 500)} random steps per round (uniform in [-0.3, 0.3]), {rounds} rounds after",
        "a warm-up, ours and Meta-World's interleaved per round; medians. Ours: `envs.make(suite, task)` (Gymnasium's",
        "order and passive checks, shape / NaN checks, info); Meta-World's: its env class after `set_task`, `step()`.",
        "",
        "| task | ours steps/s | Meta-World steps/s | ratio |",
        "|---|---|---|---|",
    ]
    lines += [f"| {t} | {a:.0f} | {b:.0f} | {a / b:.2f} |" for t, a, b in rows]
    lines.append(f"| **median** | {statistics.median(r[1] for r in rows):.0f} | {statistics.median(r[2] for r in rows):.0f} "
                 f"| {statistics.median(ratios):.2f} (min {min(ratios):.2f}) |")
    return lines
