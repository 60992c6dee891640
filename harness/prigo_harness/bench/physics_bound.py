"""How far a recorded run is from the physics bound (section 5 of ``bench-runner``).

A sample of a recorded run's episodes is replayed from their keys by the run's own
:class:`~prigo_harness.run.worker.Worker` (so the records must come out equal, timings
aside, and the replay says whether they did), with a clock around the native substeps:
the physics and control loop that every executed step and every step of the oracle's
look-ahead needs, already in the Rust core at about 90% of the MuJoCo-only bound
(``results/bench/stepping.md``). Everything else (the networks, the guidance, the expert's
decisions, Python) could in principle shrink to nothing; the physics cannot without
changing the records. So per arm

    bound on the speed-up = episode time / physics time,

and the run's own summed episode time (its records' ``wall_s``) times each arm's physics
share is the least time the same records can take at this physics. The clock wraps the
stepper's ``substeps`` (one Python call per run of substeps, a few per env step), so its
own cost is a few hundred nanoseconds per env step.

Example (two short episodes of a recorded run; the shipped quick run is one)::

    >>> from pathlib import Path
    >>> from prigo_harness.bench.physics_bound import measure
    >>> m = measure(Path("results/quick"), tasks=(0,), suites=("libero_goal",), arms=("nopg",), policies=("fp",))
    >>> m["differ"], sorted(m["arms"]), 0 < m["arms"]["nopg"]["physics_s"] < m["arms"]["nopg"]["seconds"]
    (0, ['nopg'], True)
"""

from __future__ import annotations

import contextlib
import time
from collections import defaultdict
from pathlib import Path
from typing import Any, Dict, Iterator, List, Optional, Sequence

from ..errors import ConfigError

#: The parts of an episode's time the clock tells apart.
PARTS = ("physics_s", "lookahead_physics_s", "lookahead_s")


class PhysicsClock:
    """Seconds in the native substeps, split by whether the step is observed (the
    episode's own) or not (the oracle's look-ahead), and the look-ahead's whole time."""

    def __init__(self) -> None:
        self.seconds = dict.fromkeys(PARTS, 0.0)
        self._observed = True

    def reset(self) -> Dict[str, float]:
        out, self.seconds = self.seconds, dict.fromkeys(PARTS, 0.0)
        return out

    @contextlib.contextmanager
    def installed(self) -> Iterator["PhysicsClock"]:
        """Patches :class:`~prigo_harness.envs.native_stepping.NativeStepping` and the
        oracle's look-ahead for the duration (class attributes: every env of the process)."""
        from ..envs.native_stepping import NativeStepping
        from ..policies.oracle import OraclePredictor

        clock, step, bind, ahead = self, NativeStepping.step, NativeStepping._bind, OraclePredictor.intended_actions

        class Timed:
            def __init__(self, inner: Any) -> None:
                self._inner = inner

            def substeps(self, k: int) -> None:
                t = time.perf_counter()
                self._inner.substeps(k)
                clock.seconds["physics_s" if clock._observed else "lookahead_physics_s"] += time.perf_counter() - t

            def __getattr__(self, name: str) -> Any:
                return getattr(self._inner, name)

        def timed_step(ns: Any, action: Any, observe: bool = True) -> Any:
            clock._observed = observe
            return step(ns, action, observe)

        def timed_ahead(oracle: Any) -> Any:
            t = time.perf_counter()
            try:
                return ahead(oracle)
            finally:
                clock.seconds["lookahead_s"] += time.perf_counter() - t

        NativeStepping.step = timed_step  # type: ignore[method-assign]
        NativeStepping._bind = lambda ns: Timed(bind(ns))  # type: ignore[method-assign]
        OraclePredictor.intended_actions = timed_ahead  # type: ignore[method-assign]
        try:
            yield self
        finally:
            NativeStepping.step, NativeStepping._bind, OraclePredictor.intended_actions = step, bind, ahead  # type: ignore[method-assign]


def measure(run: Path, tasks: Sequence[int] = (0, 5), init_state: Optional[int] = None, suites: Optional[Sequence[str]] = None,
            arms: Optional[Sequence[str]] = None, policies: Optional[Sequence[str]] = None) -> Dict[str, Any]:
    """Replays the run's episodes of ``tasks`` at one init state (default: the run's
    first) with the :class:`PhysicsClock`; per arm the seconds, env steps and parts, the
    run's own summed ``wall_s`` and episode count per arm, and how many replays differ
    from their records."""
    from ..report.replay import differences, load_run
    from ..run.episodes import episode_keys
    from ..run.worker import Worker, one_thread_per_worker

    one_thread_per_worker()
    cfg, checkpoints, records = load_run(run)
    init = cfg.first_init_state if init_state is None else init_state
    chosen = [k for k in episode_keys(cfg) if k.task in tasks and k.init_state == init and k.chain is None
              and (suites is None or k.suite in suites) and (arms is None or k.arm in arms)
              and (policies is None or k.policy in policies) and k in records]
    if not chosen:
        raise ConfigError(f"{run}: no recorded episode of tasks {list(tasks)} at init state {init} to replay")
    worker = Worker(cfg, checkpoints)
    worker.run(chosen[0])  # warm-up: models and envs load outside the clock
    clock = PhysicsClock()
    per_arm: Dict[str, Dict[str, float]] = defaultdict(lambda: {"seconds": 0.0, "steps": 0, "episodes": 0, **dict.fromkeys(PARTS, 0.0)})
    differ = 0
    with clock.installed():
        for key in chosen:
            clock.reset()
            t = time.perf_counter()
            rec = worker.run(key)
            seconds = time.perf_counter() - t
            a = per_arm[key.arm]
            a["seconds"] += seconds
            a["steps"] += rec.get("steps", 0)
            a["episodes"] += 1
            for part, s in clock.reset().items():
                a[part] += s
            differ += bool(differences(records[key], rec))
    worker.close()
    run_wall: Dict[str, float] = defaultdict(float)
    run_eps: Dict[str, int] = defaultdict(int)
    for r in records.values():
        run_wall[r["arm"]] += r.get("wall_s", 0.0)
        run_eps[r["arm"]] += 1
    return {"run": str(run), "episodes": len(chosen), "differ": differ, "arms": dict(per_arm),
            "run_wall_s": dict(run_wall), "run_episodes": dict(run_eps), "tasks": list(tasks), "init_state": init}


def section_physics_bound(a: Any) -> List[str]:
    m = measure(Path(a.bound_run), tasks=tuple(int(t) for t in a.bound_tasks.split(",")))
    rows, least, total = [], 0.0, 0.0
    for arm, p in m["arms"].items():
        phys = p["physics_s"] + p["lookahead_physics_s"]
        n = max(1, p["steps"])
        share = phys / p["seconds"]
        wall = m["run_wall_s"].get(arm, 0.0)
        least += wall * share
        total += wall
        rows.append(f"| {arm} | {p['episodes']} | {p['steps']} | {1e3 * p['seconds'] / n:.2f} | {1e3 * p['physics_s'] / n:.2f} | "
                    f"{1e3 * p['lookahead_physics_s'] / n:.2f} | {1e3 * (p['lookahead_s'] - p['lookahead_physics_s']) / n:.2f} | "
                    f"{1e3 * (p['seconds'] - phys - (p['lookahead_s'] - p['lookahead_physics_s'])) / n:.2f} | "
                    f"{100 * share:.0f}% | {1 / share:.2f}x |")
    bound = total / least if least else float("inf")
    return [
        f"## 5. The physics bound of a recorded run ({m['run']}: {m['episodes']} of its episodes replayed)",
        "",
        f"Tasks {', '.join(map(str, m['tasks']))} of every suite at init state {m['init_state']}, every policy and arm, replayed "
        "by the run's own Worker with a clock around the native substeps (`bench/physics_bound.py`). Replays whose "
        f"record differs from the recorded one (timings aside): {m['differ']}. Per executed env step:",
        "",
        "| arm | episodes | env steps | ms per env step | physics (episode) | physics (look-ahead) | look-ahead besides "
        "physics (expert, state copy) | the rest (networks, guidance, Python) | physics share | bound on the speed-up |",
        "|---|---|---|---|---|---|---|---|---|---|",
        *rows,
        "",
        f"The run's records sum to {total / 60:.1f} min of episode time ({sum(m['run_episodes'].values())} episodes); "
        f"at each arm's physics share the same records need at least {least / 60:.1f} min of physics, so no change that "
        f"keeps the records and this physics makes the run more than {bound:.2f}x faster.",
    ]
