"""Scale-out benchmark (`python -m prigo_harness bench-scale`), written to
``results/bench/scale.md``; every number is measured side by side in this one run, on
the same episodes:

1. episodes per minute with the process pool (2 workers), Ray (2 workers) and Ray
   (1 worker), each from a cold start (Ray: a fresh local instance);
2. Ray's overhead per episode (Ray wall time minus the process pool's, per episode)
   and its dispatch cost (round trips of an actor call that returns a real record);
3. the full profile's wall time on 1, 8 and 64 cores, projected from the measured cost
   per env step and the full profile's episodes, chains and step budgets.

Example (a smoke run; see the README for a meaningful size):
    python -m prigo_harness bench-scale --episodes 1 --tasks 0 --step-budget 16 --out /tmp/scale.md
"""

from __future__ import annotations

import argparse
import json
import os
import time
from collections import Counter
from pathlib import Path
from typing import Any, Dict, List, Optional

from ..cli import command_parser
from ..envs.spec import load_suite
from ..run.config import RunConfig, Runtime, load
from ..run.episodes import EpisodeKey, episode_keys
from ..run.executors import execute
from ..suite_kinds import kind_of
from ..vocabulary import CHAIN_LENGTH

CORES = (1, 8, 64)


class _Echo:
    """An actor that returns a canned record: a Ray call without the episode."""

    def __init__(self, record: Dict[str, Any]) -> None:
        self.record = record

    def run(self, key: EpisodeKey) -> Dict[str, Any]:
        return self.record


def _measured(records: List[Dict[str, Any]]) -> List[str]:
    drop = {"wall_s", "sample_ms"}
    return sorted(json.dumps({k: v for k, v in r.items() if k not in drop}, sort_keys=True) for r in records)


def time_pool(cfg: RunConfig, keys: List[EpisodeKey], root: Optional[str]) -> Dict[str, Any]:
    t = time.perf_counter()
    recs = list(execute(Runtime(workers=2, executor="process", checkpoints=root), cfg, keys))
    return {"total_s": time.perf_counter() - t, "records": recs}


def time_ray(cfg: RunConfig, keys: List[EpisodeKey], workers: int, root: Optional[str], calls: int) -> Dict[str, Any]:
    """A fresh local Ray instance with `workers` actors: startup, episodes, and (with
    `calls` > 0) the dispatch cost of an echo actor on the same instance."""
    from ..run.executors.ray import IN_FLIGHT, RayExecutor

    t = time.perf_counter()
    with RayExecutor(None, workers) as rx:
        rx.start(cfg, root)
        startup = time.perf_counter() - t
        t = time.perf_counter()
        recs = list(rx.run(keys))
        run_s = time.perf_counter() - t
        out: Dict[str, Any] = {"startup_s": startup, "run_s": run_s, "total_s": startup + run_s, "records": recs}
        if calls > 0:
            ray = rx.ray
            echo = ray.remote(_Echo).options(num_cpus=0).remote(recs[0])
            ray.get(echo.run.remote(keys[0]))  # warm
            t = time.perf_counter()
            for _ in range(calls):  # one in flight: the full round trip
                ray.get(echo.run.remote(keys[0]))
            out["roundtrip_s"] = (time.perf_counter() - t) / calls
            t = time.perf_counter()
            pending = []
            for _ in range(calls):  # IN_FLIGHT in flight, as the executor runs: the driver's cost
                pending.append(echo.run.remote(keys[0]))
                if len(pending) >= IN_FLIGHT:
                    ray.get(pending.pop(0))
            ray.get(pending)
            out["dispatch_s"] = (time.perf_counter() - t) / calls
            ray.kill(echo)
    return out


def full_profile() -> Dict[str, Any]:
    """The full profile's episodes per suite and their step budgets (upper bound: every
    episode runs its whole budget; a chain all of its subtasks, each with its own budget)."""
    keys = episode_keys(load("full"))
    per_suite = Counter(k.suite for k in keys)
    steps = {s: n * load_suite(s).step_budget * (CHAIN_LENGTH if kind_of(s).chained else 1) for s, n in per_suite.items()}
    return {"episodes": len(keys), "per_suite": dict(per_suite), "steps": sum(steps.values()), "steps_per_suite": steps}


def project(steps: float, episodes_n: int, step_s: float, dispatch_s: float, startup_s: float, cores: int, ray: bool) -> float:
    """Projected wall seconds: the env steps spread over `cores` workers; for Ray plus
    its startup, and never faster than the driver can dispatch the episodes."""
    work = steps * step_s / cores
    return startup_s + max(work, episodes_n * dispatch_s) if ray else work


def _h(s: float) -> str:
    return f"{s / 3600:.1f} h" if s >= 3600 else f"{s / 60:.1f} min"


def report(a: argparse.Namespace, n: int, steps: int, pool: Dict, r2: Dict, r1: Dict, full: Dict, same: bool, elapsed: float) -> str:
    def epm(s: float) -> str:
        return f"{60 * n / s:.1f}"

    step_s = r1["run_s"] / steps  # one worker, steady state: the cost of an env step
    over_total = (r2["total_s"] - pool["total_s"]) / n
    over_run = (r2["run_s"] - pool["total_s"]) / n
    ep_steps = steps / n
    lines = [
        "# Scale-out benchmark: process pool vs Ray",
        "",
        f"Command: `python -m prigo_harness bench-scale --suites {a.suites} --tasks {a.tasks} --episodes {a.episodes} "
        f"--policies {a.policies} --step-budget {a.step_budget}"
        + (f" --checkpoints {a.checkpoints}" if a.checkpoints else "")
        + f"` ({time.strftime('%Y-%m-%d')}, {os.cpu_count()} cores, "
        f"load average {os.getloadavg()[0]:.1f} at the end; {elapsed:.0f} s).",
        "",
        f"## 1. Episodes per minute: the same {n} episodes ({steps} env steps, both arms), cold starts",
        "",
        "| executor | workers | startup (s) | episodes (s) | total (s) | episodes/min | episodes/min after startup |",
        "|---|---|---|---|---|---|---|",
        f"| process pool | 2 | (in total) | - | {pool['total_s']:.1f} | {epm(pool['total_s'])} | - |",
        f"| Ray | 2 | {r2['startup_s']:.1f} | {r2['run_s']:.1f} | {r2['total_s']:.1f} | {epm(r2['total_s'])} | {epm(r2['run_s'])} |",
        f"| Ray | 1 | {r1['startup_s']:.1f} | {r1['run_s']:.1f} | {r1['total_s']:.1f} | {epm(r1['total_s'])} | {epm(r1['run_s'])} |",
        "",
        f"Ray 2 vs 1 workers, after startup: {r1['run_s'] / r2['run_s']:.2f}x. "
        f"Records identical in all three (timings aside): {'yes' if same else 'NO'}.",
        "",
        "## 2. Ray overhead",
        "",
        "| per episode, total: (Ray 2 - pool 2) / episodes | the same without Ray's startup | Ray startup (instance + actors) | call round trip | dispatch per episode (2 in flight) |",
        "|---|---|---|---|---|",
        f"| {1000 * over_total:+.0f} ms | {1000 * over_run:+.0f} ms | {r2['startup_s']:.1f} s | {1000 * r1['roundtrip_s']:.2f} ms | {1000 * r1['dispatch_s']:.2f} ms |",
        "",
        f"The pool's time includes its own start (spawning, importing the simulator); the call round trip and "
        f"dispatch cost are of an actor call returning one of the real records ({a.dispatch_calls} calls).",
        "",
        "## 3. The full profile, projected",
        "",
        f"{full['episodes']} episodes (" + ", ".join(f"{s} {c}" for s, c in sorted(full["per_suite"].items())) + "); "
        f"{full['steps'] / 1e6:.1f} M env steps if every episode runs its whole step budget (chains: {CHAIN_LENGTH} subtasks), "
        f"from {1000 * step_s:.2f} ms per env step (Ray, 1 worker, after startup; {ep_steps:.0f} steps per benchmark episode).",
        "",
        "| cores | process pool | Ray | Ray, episodes as long as here |",
        "|---|---|---|---|",
    ]
    for c in CORES:
        pool_t = project(full["steps"], full["episodes"], step_s, 0.0, 0.0, c, ray=False)
        ray_t = project(full["steps"], full["episodes"], step_s, r1["dispatch_s"], r2["startup_s"], c, ray=True)
        short = project(full["episodes"] * ep_steps, full["episodes"], step_s, r1["dispatch_s"], r2["startup_s"], c, ray=True)
        lines.append(f"| {c} | {_h(pool_t)} | {_h(ray_t)} | {_h(short)} |")
    lines += [
        "",
        "Model: wall = env steps x cost per step / cores; Ray adds its startup and is never faster than the driver "
        "dispatches (episodes x dispatch cost). One machine of that many cores for the process pool, a cluster for "
        "Ray. Upper bound: successful episodes stop early. The cost per step was measured on this machine under the "
        "load above; on busy cores it is pessimistic.",
        "",
    ]
    return "\n".join(lines)


def main(argv: Optional[List[str]] = None) -> int:
    p = command_parser("bench-scale", __doc__.splitlines()[0])
    p.add_argument("--suites", default="libero_goal", help="comma-separated suites")
    p.add_argument("--tasks", default="0,1,2,3", help="comma-separated task indices")
    p.add_argument("--episodes", type=int, default=2, help="init states per task (chains per arm)")
    p.add_argument("--policies", default="fp")
    p.add_argument("--step-budget", type=int, default=160, help="step budget of each benchmark episode")
    p.add_argument("--dispatch-calls", type=int, default=300, help="actor calls timed for the dispatch cost")
    p.add_argument("--checkpoints")
    p.add_argument("--out", default="results/bench/scale.md")
    a = p.parse_args(argv)
    t0 = time.perf_counter()
    split = lambda s: [v for v in s.replace(",", " ").split() if v]  # noqa: E731
    cfg = load("quick", suites=tuple(split(a.suites)), policies=tuple(split(a.policies)),
               tasks=tuple(int(t) for t in split(a.tasks)), n_init_states=a.episodes, n_chains=a.episodes,
               step_budget=a.step_budget)
    keys = episode_keys(cfg)
    print(f"{len(keys)} episodes, each with the process pool (2), Ray (2) and Ray (1)", flush=True)
    pool = time_pool(cfg, keys, a.checkpoints)
    print(f"process pool, 2 workers: {pool['total_s']:.1f} s", flush=True)
    r2 = time_ray(cfg, keys, 2, a.checkpoints, 0)
    print(f"Ray, 2 workers: {r2['total_s']:.1f} s", flush=True)
    r1 = time_ray(cfg, keys, 1, a.checkpoints, a.dispatch_calls)
    print(f"Ray, 1 worker: {r1['total_s']:.1f} s", flush=True)
    same = _measured(pool["records"]) == _measured(r2["records"]) == _measured(r1["records"])
    steps = sum(int(r.get("steps", 0)) for r in r1["records"]) or 1
    text = report(a, len(keys), steps, pool, r2, r1, full_profile(), same, time.perf_counter() - t0)
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    Path(a.out).write_text(text)
    print(text)
    return 0
