"""Proof that native stepping equals robosuite's (`python -m prigo_harness verify-stepping`),
written to ``results/stepping_equality.md`` (and ``.json``).

Per suite, both steppings side by side:

1. one step from the same state: the largest joint position / velocity difference over
   states visited by the expert (and random actions);
2. 200-step paths of random actions in free space, of uniform random actions that hit
   the table and objects, and of the closed-loop expert: the largest end-effector
   distance between the two paths, next to the same distance between robosuite and
   robosuite whose state was nudged by 1e-14 — the simulator's own sensitivity, which
   bounds what any reimplementation can achieve;
3. the scripted experts on 50 init states (init state i on task i mod #tasks; chains
   0..49): success and episode length under each stepping, which must be identical.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any, Callable, List, Optional

import numpy as np

from .. import envs
from ..cli import command_parser
from ..envs.experts import Expert
from ..envs.spec import load_suite
from ..rollout import rollout
from ..suite_kinds import kind_of
from ..vocabulary import SUITES


def maker(suite: str) -> Callable[[str, int], Any]:
    """(stepping, task or chain) -> env of ``suite`` (from :func:`prigo_harness.envs.make`)."""
    if kind_of(suite).chained:
        return lambda stepping, i: envs.make(suite, chain=i, stepping=stepping)
    return lambda stepping, i: envs.make(suite, i, stepping=stepping)


def scene(env: Any) -> Any:
    """The robosuite scene under a (wrapped) suite env."""
    return env.unwrapped.sim_env


def copy_state(src: Any, dst: Any) -> None:
    """dst's physics, solver warm start and gripper command memory set to src's."""
    a, b = scene(src), scene(dst)
    b.sim.set_state_from_flattened(a.sim.get_state().flatten())
    # The constraint solver starts from the last accelerations: without them the two
    # solves stop at different points within the solver's tolerance (~1e-7 in qvel).
    b.sim.data.qacc_warmstart[:] = a.sim.data.qacc_warmstart
    b.sim.forward()
    b.robots[0].gripper["right"].current_action = np.array(a.robots[0].gripper["right"].current_action)


def one_step(make: Callable[[str, int], Any], states: int) -> dict:
    """|dqpos|, |dqvel| after one step from a shared state, over ``states`` states."""
    a, b = make("robosuite", 0), make("native", 0)
    a.reset(seed=0, options={"init_state": 0})
    b.reset(seed=0, options={"init_state": 0})
    ex, rng = Expert(a.unwrapped), np.random.default_rng(0)
    diffs = []
    for i in range(states):
        act = ex.act() if i % 2 == 0 else rng.uniform(-1, 1, 7)
        copy_state(a, b)
        _, _, term, trunc, _ = a.step(act)
        b.step(act)
        da, db = scene(a).sim.data, scene(b).sim.data
        diffs.append((float(np.abs(da.qpos - db.qpos).max()), float(np.abs(da.qvel - db.qvel).max()), da.ncon != db.ncon))
        if term or trunc:
            # Both: after a reset robosuite's controller computes its first substep from the
            # state it cached at the reset, which the native step reproduces.
            a.reset(seed=0, options={"init_state": i + 1})
            b.reset(seed=0, options={"init_state": i + 1})
            ex = Expert(a.unwrapped)
    a.close()
    b.close()
    worst = [max(q, v) for q, v, _ in diffs]
    return {"states": states, "max_dqpos": max(q for q, _, _ in diffs), "max_dqvel": max(v for _, v, _ in diffs),
            "median": float(np.median(worst)), "within_1e9": sum(w <= 1e-9 for w in worst),
            "contact_count_differs": sum(c for _, _, c in diffs)}


class FreeSpaceRandom:
    """Random actions that keep the hand in free space: uniform noise on every dimension
    plus a pull back toward the start pose (full action at 5 cm / 0.5 rad off), so the
    hand wanders within ~10 cm of where it started, above the objects."""

    def __init__(self, env: Any, noise: np.ndarray) -> None:
        self.sim, self.noise, self.t = scene(env), noise, 0
        self.p0, self.r0 = self.sim.eef_pos(), self.sim.eef_mat()

    def act(self) -> np.ndarray:
        u = self.noise[self.t]
        self.t += 1
        p, r = self.sim.eef_pos(), self.sim.eef_mat()
        back_rot = 0.5 * sum(np.cross(r[:, i], self.r0[:, i]) for i in range(3))
        a = np.concatenate([0.6 * u[:3] + (self.p0 - p) / 0.05, 0.6 * u[3:6] + back_rot / 0.5, [np.sign(u[6])]])
        return np.clip(a, -1.0, 1.0)


def paths(make: Callable[[str, int], Any], steps: int) -> dict:
    """Largest end-effector distance to robosuite's path: native, and nudged robosuite.

    ``free_random``: :class:`FreeSpaceRandom`; ``iid_random``: uniform actions with no
    pull back (the hand hits the table and the objects); ``expert``: the scripted expert.
    """
    out = {}
    for kind in ("free_random", "iid_random", "expert"):
        trio = {k: make("native" if k == "native" else "robosuite", 0) for k in ("robosuite", "native", "nudged")}
        for e in trio.values():
            e.reset(seed=0, options={"init_state": 1})
        scene(trio["nudged"]).sim.data.qvel[0] += 1e-14
        noise = np.random.default_rng(2).uniform(-1, 1, (steps, 7))
        if kind == "expert":
            agents = {k: Expert(e.unwrapped) for k, e in trio.items()}
        elif kind == "free_random":
            agents = {k: FreeSpaceRandom(e, noise) for k, e in trio.items()}
        dev = {"native": 0.0, "nudged": 0.0}
        live = dict(trio)
        # The three envs step in lockstep (not one rollout each) to compare every step.
        for t in range(steps):
            for k, e in list(live.items()):
                _, _, term, trunc, _ = e.step(noise[t] if kind == "iid_random" else agents[k].act())
                if term or trunc:
                    del live[k]
            if "robosuite" not in live:
                break
            ref = scene(trio["robosuite"]).eef_pos()
            for k in dev:
                dev[k] = max(dev[k], float(np.linalg.norm(scene(trio[k]).eef_pos() - ref)))
        out[kind] = {"native_mm": 1e3 * dev["native"], "nudged_robosuite_mm": 1e3 * dev["nudged"]}
        for e in trio.values():
            e.close()
    return out


def expert_outcomes(suite: str, make: Callable[[str, int], Any], n: int) -> dict:
    """Expert success and length on ``n`` init states (chains: chains 0..n-1) per stepping."""
    ntasks = 1 if kind_of(suite).chained else len(load_suite(suite).tasks)
    res: dict[str, list] = {"robosuite": [], "native": []}
    secs = {"robosuite": 0.0, "native": 0.0}
    for stepping in res:
        open_envs: dict[int, Any] = {}
        for i in range(n):
            key = i if kind_of(suite).chained else i % ntasks
            if key not in open_envs:
                open_envs[key] = make(stepping, key)
            env = open_envs[key]
            t0 = time.perf_counter()
            out = rollout(env, Expert(env.unwrapped), seed=0, init_state=0 if kind_of(suite).chained else i)
            secs[stepping] += time.perf_counter() - t0
            res[stepping].append((out.success, out.steps))
            if kind_of(suite).chained:
                open_envs.pop(key).close()
        for e in open_envs.values():
            e.close()
    pairs = list(zip(res["robosuite"], res["native"]))
    return {
        "episodes": n,
        "success": {k: sum(s for s, _ in v) for k, v in res.items()},
        "identical_success": all(x[0] == y[0] for x, y in pairs),
        "length_differs": [i for i, (x, y) in enumerate(pairs) if x[1] != y[1]],
        "max_length_difference": max(abs(x[1] - y[1]) for x, y in pairs),
        "seconds": secs,
        "per_episode": res,
    }


def report(rows: List[dict], cmd: str, path_steps: int) -> str:
    lines = ["# Native stepping vs robosuite stepping", "",
             f"`{cmd}` on this machine. Native: the OSC_POSE + gripper control step and its 25",
             "substeps in the Rust core (`prigo_harness.envs.native_stepping`); robosuite: its own Python.", "",
             "## One step from the same state", "",
             "| suite | states | median max abs. diff | states within 1e-9 | max abs. joint position diff | max abs. joint velocity diff | states where the contact count differs after the step |",
             "|---|---|---|---|---|---|---|"]
    for r in rows:
        o = r["one_step"]
        lines.append(f"| {r['suite']} | {o['states']} | {o['median']:.1e} | {o['within_1e9']} | {o['max_dqpos']:.1e} | "
                     f"{o['max_dqvel']:.1e} | {o['contact_count_differs']} |")
    lines += ["", f"## End-effector paths ({path_steps} steps): largest distance to robosuite's path", "",
              "| suite | actions | native (mm) | robosuite nudged by 1e-14 (mm) |", "|---|---|---|---|"]
    for r in rows:
        for kind, p in r["paths"].items():
            lines.append(f"| {r['suite']} | {kind} | {p['native_mm']:.2e} | {p['nudged_robosuite_mm']:.2e} |")
    lines += ["", "## Scripted experts", "",
              "| suite | episodes | successes robosuite | successes native | identical success per episode | episodes whose length differs (max steps) | time robosuite / native (s) |",
              "|---|---|---|---|---|---|---|"]
    for r in rows:
        e = r["experts"]
        lines.append(f"| {r['suite']} | {e['episodes']} | {e['success']['robosuite']} | {e['success']['native']} | "
                     f"{'yes' if e['identical_success'] else 'no'} | {len(e['length_differs'])} ({e['max_length_difference']}) | "
                     f"{e['seconds']['robosuite']:.0f} / {e['seconds']['native']:.0f} |")
    lines += ["", "The two steppings differ only in floating-point order (matrix inverses, sums), so one step",
              "agrees to ~1e-15, except where a contact appears or vanishes within the step at its distance",
              "threshold in one run and not in the other (last column of the first table). Over many steps MuJoCo's contact solver can amplify such differences, as it",
              "amplifies a 1e-14 nudge of robosuite's own state: the last column is that baseline. free_random:",
              "uniform noise plus a pull back to the start pose (the hand stays in free space); iid_random:",
              "uniform actions with no pull back, which drive the hand into the table and the objects.", ""]
    return "\n".join(lines)


def main(argv: Optional[List[str]] = None) -> int:
    ap = command_parser("verify-stepping", __doc__.split("\n\n")[0])
    ap.add_argument("--suites", nargs="*", default=list(SUITES), choices=SUITES)
    ap.add_argument("--expert-episodes", type=int, default=50,
                    help="expert episodes per suite, the i-th on task i mod tasks from init state i (chains: chain i)")
    ap.add_argument("--one-step-states", type=int, default=100)
    ap.add_argument("--path-steps", type=int, default=200)
    ap.add_argument("--out", type=Path, default=Path("results") / "stepping_equality.md")
    a = ap.parse_args(argv)
    rows = []
    for suite in a.suites:
        make = maker(suite)
        rows.append({"suite": suite, "one_step": one_step(make, a.one_step_states), "paths": paths(make, a.path_steps),
                     "experts": expert_outcomes(suite, make, a.expert_episodes)})
        a.out.parent.mkdir(parents=True, exist_ok=True)
        a.out.with_suffix(".json").write_text(json.dumps(rows, indent=1))
        print(f"{suite}: {json.dumps({k: v for k, v in rows[-1].items() if k != 'experts'})} "
              f"experts: identical success={rows[-1]['experts']['identical_success']}", flush=True)
    cmd = "python -m prigo_harness verify-stepping" + (f" --suites {' '.join(a.suites)}" if a.suites != list(SUITES) else "")
    a.out.write_text(report(rows, cmd, a.path_steps))
    print(a.out.read_text())
    return 0
