"""What a run evaluates against what its checkpoints learned from.

A checkpoint trained by this harness records, in its ``info.training_states``, the init
states (per task) and the chains its demos started from (``DemoArrays.training_states``).
A run evaluates, per suite, the init states ``first_init_state ..`` of its tasks (the
chains suite: chains ``0 .. n_chains - 1``, each from init state 0). Any state in both is
a result measured on training data, and so is a chain the checkpoint was selected on
(``info.selection.chains``): :func:`check` refuses the run (``ConfigError``, exit
2, nothing written) unless ``--allow-training-states`` is given, and then the manifest
names every overlap. A checkpoint that records nothing (built before the record existed)
is named ``unrecorded`` in the manifest and in one warning line (:func:`warn_unrecorded`): whether it learned from the
evaluated states is unknown.

Example:
    >>> learned = {"recorded": True, "init_states": {"press_the_button": [0, 1000]}, "chains": []}
    >>> overlap(learned, {"press_the_button": {0, 1, 2}}, set())
    ['press_the_button: init states [0]']
    >>> overlap(learned, {"press_the_button": {5}}, set())
    []
"""

from __future__ import annotations

import sys
from typing import Any, Dict, List, Optional, Set

from ..errors import ConfigError
from ..suite_kinds import kind_of

UNRECORDED = "unrecorded"


def evaluated(cfg: Any, suite: str) -> tuple[Dict[str, Set[int]], Set[int]]:
    """(init states per task name, chains) that ``cfg`` evaluates on ``suite``."""
    from ..envs.spec import load_suite

    spec = load_suite(suite)
    if kind_of(suite).chained:
        return {"*": {0}}, set(range(cfg.n_chains))
    tasks = range(len(spec.tasks)) if cfg.tasks == "all" else cfg.tasks
    inits = set(range(cfg.first_init_state, cfg.first_init_state + cfg.n_init_states))
    return {spec.tasks[t].name: inits for t in tasks}, set()


def overlap(learned: Dict[str, Any], per_task: Dict[str, Set[int]], chains: Set[int]) -> List[str]:
    """The evaluated states a checkpoint learned from, as readable lines (``*``: any task)."""
    out = []
    for task, inits in learned.get("init_states", {}).items():
        want = per_task.get("*", set()) | per_task.get(task, set())
        both = sorted(want & set(inits))
        if both:
            out.append(f"{task}: init states {both}")
    both_chains = sorted(chains & set(learned.get("chains", [])))
    if both_chains:
        out.append(f"chains {both_chains}")
    return out


def warn_unrecorded(states: Dict[str, Any]) -> None:
    """One line naming the checkpoints that do not record their training states."""
    names = [k for k, v in states.items() if v.get("training_states") == UNRECORDED]
    if names:
        print(f"run: WARNING: {len(names)} checkpoint(s) do not record the init states they learned from, so they may have "
              f"learned from the states this run evaluates: {', '.join(names)}", file=sys.stderr)


def learned_states(model: Any) -> Optional[Dict[str, Any]]:
    """A loaded checkpoint's record of its training states, or None if it has none."""
    from ..policies.checkpoints import meta

    rec = (meta(model).get("info") or {}).get("training_states")
    return rec if isinstance(rec, dict) and rec.get("recorded") else None


def selection_chains(model: Any) -> List[int]:
    """The chains a loaded checkpoint was selected on (``info.selection.chains``; none for
    task suites, whose selection states 50-59 no table reports)."""
    from ..policies.checkpoints import meta

    return list(((meta(model).get("info") or {}).get("selection") or {}).get("chains") or [])


def check(cfg: Any, suite: str, name: str, model: Any, allow: bool) -> Dict[str, Any]:
    """The manifest's ``training_states`` entry of one checkpoint (see the module
    docstring); raises :class:`ConfigError` on an overlap unless ``allow``."""
    rec = learned_states(model)
    if rec is None:
        return {"training_states": UNRECORDED}
    per_task, chains = evaluated(cfg, suite)
    lines = overlap(rec, per_task, chains)
    selected = sorted(chains & set(selection_chains(model)))
    if selected:
        lines.append(f"selected on chains {selected}")
    if lines and not allow:
        raise ConfigError(f"{suite}/{name} learned from states this run evaluates ({'; '.join(lines)}); evaluate other "
                          "init states, retrain on training states (demos start at 1000), or pass --allow-training-states "
                          "to run anyway with the overlap named in the manifest")
    if lines:
        print(f"run: WARNING: {suite}/{name} learned from evaluated states: {'; '.join(lines)}", file=sys.stderr)
    return {"training_states": "overlap" if lines else "disjoint", **({"training_overlap": lines} if lines else {})}
