"""``chain-first-subtasks``: where a chain policy's weak subtasks fail, told apart from the
chaining. Each evaluation chain whose *first* subtask is one of ``--subtasks`` runs
(unguided, the reference policy, seed = the chain) from the evaluation scene (init state 0,
as every run starts a chain) and again from a calibration scene (50-59 in turn); a
subtask that fails as often there as later in the chains fails on its own, not by the
drift the earlier subtasks leave. For each failed attempt it reports how far each block
moved and turned, so a wrong-object failure (another block moved) is told apart from an
unfinished one (the named block moved part of the way). Writes a Markdown table.

Example (one chain of one subtask, the shipped FP):
    >>> from prigo_harness.tools.chain_first_subtasks import attempts
    >>> rows = attempts("fp", ["open_drawer"], chains=1)
    >>> [(r["subtask"], r["scene"]) for r in rows], all(set(r["blocks"]) == {"red", "green", "blue"} for r in rows)
    ([('open_drawer', 0), ('open_drawer', 50)], True)
"""

from __future__ import annotations

import sys
from collections import defaultdict
from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence

import numpy as np

from ..cli import command_parser
from ..errors import ConfigError
from ..vocabulary import CHAIN_SUITE, EVALUATION_CHAINS

BLOCKS = ("red", "green", "blue")


def _wrapped(deg: float) -> float:
    """An angle difference in (-180, 180]."""
    return -((-deg + 180.0) % 360.0 - 180.0)


def attempts(policy: str, subtasks: Sequence[str], chains: int, root: Optional[str] = None) -> List[Dict[str, Any]]:
    """One row per (chain, scene): the first subtask, whether it was completed, and each
    block's planar displacement (cm) and turn (degrees) over the attempt."""
    from .. import envs
    from ..envs.spec import load_suite
    from ..kinds.chains.env import load_chains
    from ..policies.factory import make_policy
    from ..policies.wrapper import PrimitiveGuidanceWrapper
    from ..rollout import rollout
    from ..run.worker import one_thread_per_worker

    one_thread_per_worker()
    spec = load_suite(CHAIN_SUITE)
    for s in subtasks:
        spec.task(s)  # an unknown name is a ConfigError naming the valid ones
    table = load_chains()
    chosen = [c for c in EVALUATION_CHAINS if table[c][0] in subtasks][:chains]
    if not chosen:
        raise ConfigError(f"no evaluation chain starts with {', '.join(subtasks)}")
    p = make_policy(CHAIN_SUITE, policy, root=root)
    rows = []
    calibration = spec.calibration_init_states or 10
    for j, c in enumerate(chosen):
        env = envs.make(CHAIN_SUITE, chain=c)
        w = PrimitiveGuidanceWrapper(env, p, n_action_steps=p.n_action_steps)
        sim = env.unwrapped.sim_env
        for scene in (0, spec.num_init_states + j % calibration):
            start: Dict[str, Any] = {}
            first_done: Dict[str, Any] = {}

            def poses() -> Dict[str, Any]:
                return {b: (sim.pos(f"{b}_block")[:2].copy(), sim.yaw(f"{b}_block")) for b in BLOCKS}

            def before(obs: Any, action: Any) -> None:
                if not start:
                    start.update(poses())

            def after(t: Any) -> None:
                if not first_done and (t.reward > 0 or t.terminated or t.truncated):  # the first subtask's end
                    first_done.update(poses(), ok=t.reward > 0)

            rollout(w, seed=c, init_state=scene, chain=c, before_step=before, on_step=after)
            rows.append({"chain": c, "subtask": table[c][0], "scene": scene, "success": bool(first_done["ok"]),
                         "blocks": {b: (100 * float(np.linalg.norm(first_done[b][0] - start[b][0])),
                                        abs(_wrapped(float(np.degrees(first_done[b][1] - start[b][1]))))) for b in BLOCKS}})
        w.close()
    return rows


def table(rows: List[Dict[str, Any]]) -> List[str]:
    by: Dict[str, Dict[str, List[Dict[str, Any]]]] = defaultdict(lambda: defaultdict(list))
    for r in rows:
        by[r["subtask"]]["evaluation" if r["scene"] == 0 else "calibration"].append(r)
    out = ["| first subtask | evaluation scene (0) | calibration scenes (50-59) | failed: named block moved (cm) / turned (deg), median | "
           "failed: another block moved > 1 cm |", "|---|---|---|---|---|"]
    for s, parts in sorted(by.items()):
        cells = [f"{sum(r['success'] for r in parts[k])}/{len(parts[k])}" for k in ("evaluation", "calibration")]
        failed = [r for k in parts for r in parts[k] if not r["success"]]
        named = next((b for b in BLOCKS if f"_{b}_" in f"_{s}_"), None)
        moved = (f"{np.median([r['blocks'][named][0] for r in failed]):.1f} / {np.median([r['blocks'][named][1] for r in failed]):.0f}"
                 if named and failed else "-")
        other = sum(any(r["blocks"][b][0] > 1.0 for b in BLOCKS if b != named) for r in failed)
        out.append(f"| {s} | {cells[0]} | {cells[1]} | {moved} | {other}/{len(failed)} |")
    return out


def main(argv: Optional[Sequence[str]] = None) -> int:
    ap = command_parser("chain-first-subtasks", __doc__.split("\n\n")[0])
    ap.add_argument("--policy", default="fp", help="reference policy (dp, fp)")
    ap.add_argument("--subtasks", required=True, help="comma-separated subtask names")
    ap.add_argument("--chains", type=int, default=40, help="evaluation chains that start with one of them")
    ap.add_argument("--checkpoints", default=None)
    ap.add_argument("--out", type=Path, default=None, help="Markdown file (default: print)")
    a = ap.parse_args(argv)
    if a.chains < 1:
        raise ConfigError(f"--chains must be >= 1, got {a.chains}")
    rows = attempts(a.policy, [s.strip() for s in a.subtasks.split(",") if s.strip()], a.chains, a.checkpoints)
    cmd = " ".join(["python -m prigo_harness chain-first-subtasks", *(argv if argv is not None else sys.argv[1:])])
    text = "\n".join([f"# Chains: {a.policy.upper()} on first subtasks", "", f"`{cmd}`", "",
                      "Successes on the chain's first subtask (same chains, seeds and noise in both scenes).", "", *table(rows), ""])
    if a.out:
        a.out.parent.mkdir(parents=True, exist_ok=True)
        a.out.write_text(text)
    print(text)
    return 0
