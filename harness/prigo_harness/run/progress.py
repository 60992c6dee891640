"""What a run prints: a one-screen header, a progress bar with each arm's running
success, and nothing else (robosuite's log lines go to the run's ``run.log``:
:mod:`prigo_harness.console`)."""

from __future__ import annotations

import sys
from collections import defaultdict
from pathlib import Path
from typing import Any, Dict, List

from ..vocabulary import DEFAULT_VARIANT, arm_label
from .config import RunConfig, Runtime


def header(cfg: RunConfig, rt: Runtime, config_hash: str, todo: int, done: int, out: Path) -> str:
    """The run in a few lines: what, how much, where."""
    g = cfg.guidance
    arms = ", ".join(arm_label(a, t) for a, t in cfg.arm_pairs())
    tasks = "all tasks" if cfg.tasks == "all" else f"tasks {', '.join(map(str, cfg.tasks))}"
    states = cfg.init_states
    span = f"init states {states.start}-{states.stop - 1}" if len(states) > 1 else f"init state {states.start}"
    scene = "" if cfg.variant == DEFAULT_VARIANT else f", {cfg.variant} scenes"
    lines = [
        f"prigo run: profile {cfg.profile}, config {config_hash}",
        f"  suites    {', '.join(cfg.suites)} ({tasks}, {span} of each{scene}, {cfg.n_chains} chain(s) per arm)",
        f"  policies  {', '.join(cfg.policies)}   arms {arms}   seeds {', '.join(map(str, cfg.seeds))}",
        # What runs, per policy: a profile's table or the config's ``guidance``.
        *(f"  guidance  {p}: {_settings(s)}{' (guidance profile)' if s is not g else ''}" for p, s in cfg.guidance_in_effect().items()),
        f"  episodes  {todo} to run, {done} already recorded; {rt.workers} worker(s), {rt.executor} executor, {cfg.stepping} stepping",
        f"  records   {out}  (config and versions in manifest.json, robosuite's log in run.log)",
    ]
    return "\n".join(lines)


def _settings(g: Any) -> str:
    # A bounded or backtracking step is at most max_step long whatever eta: say it first.
    rule = "raw steps" if g.step_rule == "raw" else f"{g.step_rule} steps of at most {g.max_step:g}"
    return f"{rule}, eta {g.eta:g} ({g.eta_schedule}), temperature {g.temperature:g}, {g.scores} scores, window {tuple(g.window)}"


class Progress:
    """tqdm bar with each arm's running success (or chain length) in its postfix."""

    def __init__(self, total: int, initial: int, enabled: bool) -> None:
        from tqdm import tqdm

        self.bar = tqdm(total=total, initial=initial, disable=not enabled, unit="ep", dynamic_ncols=True, file=sys.stderr)
        self.score: Dict[str, List[float]] = defaultdict(list)

    def update(self, rec: Dict[str, Any]) -> None:
        arm = arm_label(rec["arm"], rec["taxonomy"])
        if "success" in rec:
            self.score[arm].append(float(rec["success"]))
        self.bar.set_postfix({a: f"{100 * sum(v) / len(v):.0f}%" for a, v in sorted(self.score.items())}, refresh=False)
        self.bar.update(1)

    def close(self) -> None:
        self.bar.close()
