"""Meta-World's scripted policies on the Meta-World suites: the "Experts" section of
results/metaworld.md (the ceiling the trained policies are measured against).

Usage:
    python -m prigo_harness metaworld-experts [--suite metaworld_mt10] [--states 10]
        [--noise 0 0.05] [--out results/metaworld.md]

Each task's expert (:class:`~prigo_harness.kinds.metaworld.expert.MetaWorldExpert`) runs
from init states 0..states-1 (the benchmark's fixed variations) within the suite's step
budget, once per ``--noise`` level (0: Meta-World's policy as shipped; 0.05: as the
demos are recorded, noise seeded per episode); success is Meta-World's ``info["success"]``.

Example:
    >>> run_task(("metaworld_mt10", "reach-v3", 2, 0.0))
    ('reach-v3', 0.0, 2, 2)
"""

from __future__ import annotations

import platform
import time
from pathlib import Path
from typing import List, Optional

from ..cli import command_parser
from ..vocabulary import METAWORLD_SUITES
from .expert_report import write_section


def episode_seed(task_index: int, init_state: int) -> int:
    """The seed of one expert episode's noise (and of the env's reset)."""
    return 1009 * task_index + init_state


def run_task(job: tuple[str, str, int, float]) -> tuple[str, float, int, int]:
    """One task's expert from init states 0..states-1; returns (task, noise, successes, states)."""
    from .. import envs
    from ..kinds.metaworld.expert import MetaWorldExpert
    from ..rollout import rollout

    suite, task, states, noise = job
    env = envs.make(suite, task=task)
    index = env.unwrapped.task_spec.index
    wins = 0
    for i in range(states):
        seed = episode_seed(index, i)
        wins += rollout(env, MetaWorldExpert(env, noise=noise, seed=seed), seed=seed, init_state=i).success
    env.close()
    return task, noise, wins, states


def main(argv: Optional[List[str]] = None) -> int:
    from .._core import wilson_interval
    from ..envs.spec import load_suite

    ap = command_parser("metaworld-experts", __doc__, raw=True)
    ap.add_argument("--suite", default=METAWORLD_SUITES[0], choices=METAWORLD_SUITES)
    ap.add_argument("--states", type=int, default=10)
    ap.add_argument("--noise", type=float, nargs="+", default=[0.0, 0.05])
    ap.add_argument("--out", type=Path, default=Path("results") / "metaworld.md")
    args = ap.parse_args(argv)
    spec = load_suite(args.suite)
    t0 = time.time()
    rows = {(t.name, n): run_task((args.suite, t.name, args.states, n)) for t in spec.tasks for n in args.noise}
    wall = time.time() - t0
    cell = lambda w, n: f"{w}/{n}"  # noqa: E731
    lines = [
        f"## Experts ({args.suite})",
        "",
        "Meta-World's scripted policies (`metaworld.policies.ENV_POLICY_MAP`, metaworld 3.0.0, mujoco 3.8.1) from",
        f"init states 0-{args.states - 1} (the variations of `metaworld.{spec.benchmark}(seed={spec.seed})`), "
        f"{spec.step_budget} steps at most, success = Meta-World's `info[\"success\"]`;",
        "noise = std of the Gaussian exploration noise on the xyz dims (the demos use 0.05).",
        f"`python -m prigo_harness metaworld-experts --suite {args.suite} --states {args.states}` "
        f"({wall:.0f} s, {platform.machine()}).",
        "",
        "| task | " + " | ".join(f"noise {n:g}" for n in args.noise) + " |",
        "|---|" + "---|" * len(args.noise),
    ]
    totals = {n: 0 for n in args.noise}
    for t in spec.tasks:
        lines.append(f"| {t.name} | " + " | ".join(cell(rows[t.name, n][2], args.states) for n in args.noise) + " |")
        for n in args.noise:
            totals[n] += rows[t.name, n][2]
    n_all = args.states * len(spec.tasks)
    ci = {n: wilson_interval(totals[n], n_all) for n in args.noise}
    lines.append("| **all** | " + " | ".join(
        f"{100 * totals[n] / n_all:.1f}% [{100 * ci[n][0]:.1f}, {100 * ci[n][1]:.1f}]" for n in args.noise) + " |")
    write_section(args.out, lines)
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
