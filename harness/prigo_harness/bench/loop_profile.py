"""Where one env step's time goes in the full loop (section 4 of ``bench-runner``): guided
episodes of the reference FP policy with native stepping under :mod:`cProfile`, every
function's own time (``tottime``, so the parts add up to the whole) put in one part of
the loop by what it is:

- the policy's chunk, PANet's prediction and the guidance's soft distribution (calls into
  the Rust core, one per chunk);
- the physics (the native substeps, Rust);
- MuJoCo called from Python (``mj_forward`` at resets);
- robosuite's Python (its observables and observation dict);
- the harness env's Python (the native stepping's timers, the scene's object state);
- the wrapper, the policy's observation histories and the rollout loop;
- everything else (numpy, the standard library).

cProfile's own cost lands on the Python parts (each Python call is timed), so they read
high against the calls into Rust; the shares of the Rust parts are the lower bound.
"""

from __future__ import annotations

import cProfile
import pstats
from typing import Any, Dict, List, Optional, Tuple

PARTS = ("policy chunk (Rust)", "PANet prediction (Rust)", "guidance soft distribution (Rust)",
         "physics: native substeps (Rust)", "MuJoCo from Python", "robosuite Python (observables, observations)",
         "harness env Python (stepping timers, scene state)", "wrapper, observation histories, rollout loop",
         "numpy and the rest")


def part_of(func: Tuple[str, int, str]) -> str:
    """The part of the loop a pstats function key ``(file, line, name)`` belongs to."""
    file, _, name = func
    for method, part in (("'sample_chunk'", PARTS[0]), ("'predict'", PARTS[1]), ("'soft_distribution'", PARTS[2]),
                         ("'substeps'", PARTS[3])):
        if method in name:
            return part
    if "mujoco" in name:
        return PARTS[4]
    if "/robosuite/" in file:
        return PARTS[5]
    if "prigo_harness/envs/" in file:
        return PARTS[6]
    if any(f"prigo_harness/{p}" in file for p in ("policies/", "rollout.py")):
        return PARTS[7]
    return PARTS[8]


def profile_loop(suite: str, policy: str, steps: int, rounds: int, root: Optional[str]) -> Dict[str, Any]:
    """Seconds per part over ``rounds`` guided episodes (after one untimed warm-up), the
    env steps they took and the chunks they sampled."""
    from .. import envs
    from ..policies import checkpoints
    from ..policies.factory import make_policy
    from ..policies.native import NativePredictor
    from ..policies.wrapper import PrimitiveGuidanceWrapper
    from ..rollout import Transition, rollout
    from ..run.config import load
    from ..vocabulary import Thresholds

    cfg = load("quick", suites=(suite,))
    pan = NativePredictor(checkpoints.load_panet(suite, "full", root=root))
    thresholds = Thresholds(*pan.model.thresholds)
    w = PrimitiveGuidanceWrapper(envs.make(suite, 0, step_budget=steps, stepping="native"), make_policy(suite, policy, root=root),
                                 pan, cfg.guidance_for(policy).build("full", thresholds), thresholds=tuple(thresholds))
    rollout(w, seed=rounds, init_state=rounds)
    counts = {"env_steps": 0, "chunks": 0}

    def on_step(t: Transition) -> None:
        counts["env_steps"] += len(t.info["labels"])
        counts["chunks"] += 1

    prof = cProfile.Profile()
    prof.enable()
    for r in range(rounds):
        rollout(w, seed=r, init_state=r, on_step=on_step)
    prof.disable()
    w.close()
    seconds = dict.fromkeys(PARTS, 0.0)
    for func, (_, _, tottime, _, _) in pstats.Stats(prof).stats.items():  # type: ignore[attr-defined]
        seconds[part_of(func)] += tottime
    return {"seconds": seconds, **counts}


def section_profile(a: Any) -> List[str]:
    p = profile_loop(a.suite, a.policy, a.steps, a.rounds, a.checkpoints)
    total = sum(p["seconds"].values())
    n = max(1, p["env_steps"])
    rows = [f"| {part} | {1e3 * s / n:.3f} | {100 * s / total:.1f}% |" for part, s in p["seconds"].items()]
    return [
        f"## 4. Profile: where one env step's time goes ({a.suite} task 0, {a.policy.upper()} guided, native stepping, "
        f"{a.rounds} episodes)",
        "",
        f"{p['env_steps']} env steps, {p['chunks']} chunks (one chunk, one PANet prediction and one soft distribution per "
        f"{p['env_steps'] / max(1, p['chunks']):.1f} env steps), {1e3 * total / n:.2f} ms per env step in all, under cProfile "
        "(`bench/loop_profile.py`: every function's own time in one part; cProfile's cost lands on the Python parts).",
        "",
        "| part of the loop | ms per env step | share |",
        "|---|---|---|",
        *rows,
    ]
