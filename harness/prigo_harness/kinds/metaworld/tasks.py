"""Meta-World suites as data: the suite files ``suites/metaworld_*.toml`` and the
benchmark's fixed task variations that serve as their init states.

A Meta-World suite file names the benchmark (``MT10`` or ``MT50``), its seed, the step
budget (Meta-World's ``max_path_length``, 500), the number of init states and the
tasks (Meta-World's env names, e.g. ``pick-place-v3``, each with an instruction). Init
state ``i`` of a task is the ``i``-th of the 50 variations (goal and object positions,
``rand_vec``) that ``metaworld.MT10(seed)`` / ``MT50(seed)`` draws for that task.
Building a benchmark takes 9 s (MT10) to 42 s (MT50) here, since it resets every env
50 times, so the variations are stored exactly (float64 as hex) in
``suites/<suite>.json`` and regenerated with::

    python -m prigo_harness.kinds.metaworld.tasks --write metaworld_mt10

Meta-World ignores ``reset(seed=...)``: what an episode starts from is fixed by the
benchmark seed and the variation alone.

Example:
    >>> from prigo_harness.envs.spec import load_suite
    >>> s = load_suite("metaworld_mt10")
    >>> s.benchmark, s.step_budget, len(s.tasks), s.tasks[2].name, s.tasks[2].instruction
    ('MT10', 500, 10, 'pick-place-v3', 'pick the puck and place it at the goal')
    >>> variation("metaworld_mt10", "reach-v3", 0).shape
    (6,)
"""

from __future__ import annotations

import argparse
import json
import pickle
from functools import cache
from typing import Any

import numpy as np

from ...errors import ConfigError
from ...envs.spec import load_suite, suites_dir

def benchmark_variations(benchmark: str, seed: int) -> dict[str, list[np.ndarray]]:
    """The 50 variations (``rand_vec``) per task that Meta-World's benchmark draws (slow)."""
    import metaworld

    bench = getattr(metaworld, benchmark)(seed=seed)
    out: dict[str, list[np.ndarray]] = {}
    for task in bench.train_tasks:
        # Meta-World's own task encoding (a pickle it makes itself, in this process).
        out.setdefault(task.env_name, []).append(np.asarray(pickle.loads(task.data)["rand_vec"], dtype=np.float64))
    return out


def write_variations(suite: str) -> None:
    """Writes ``suites/<suite>.json`` from a fresh build of the suite's benchmark."""
    spec = load_suite(suite)
    found = benchmark_variations(spec.benchmark, spec.seed)
    doc = {
        "benchmark": spec.benchmark,
        "seed": spec.seed,
        "metaworld": _metaworld_version(),
        "variations": {t.name: [[float(v).hex() for v in rv] for rv in found[t.name]] for t in spec.tasks},
    }
    (suites_dir() / f"{suite}.json").write_text(json.dumps(doc, indent=0) + "\n")


def _metaworld_version() -> str:
    from importlib.metadata import version

    return version("metaworld")


@cache
def _stored(suite: str) -> dict[str, Any]:
    path = suites_dir() / f"{suite}.json"
    if not path.is_file():
        raise ConfigError(f"{path} is missing; write it with `python -m prigo_harness.kinds.metaworld.tasks --write {suite}`")
    return json.loads(path.read_text())


def variation(suite: str, task: str, index: int) -> np.ndarray:
    """The stored ``rand_vec`` of variation ``index`` of ``task``."""
    doc = _stored(suite)
    if task not in doc["variations"]:
        raise ConfigError(f"no stored variations of {task!r} in {suite}.json")
    return np.array([float.fromhex(v) for v in doc["variations"][task][index]], dtype=np.float64)


def metaworld_task(task: str, rand_vec: np.ndarray) -> Any:
    """The ``metaworld.Task`` of one variation, as the MT benchmarks encode it (goal in the
    observation: ``partially_observable=False``)."""
    import metaworld
    from metaworld.env_dict import ALL_V3_ENVIRONMENTS

    data = {"rand_vec": np.asarray(rand_vec, dtype=np.float64), "env_cls": ALL_V3_ENVIRONMENTS[task], "partially_observable": False}
    return metaworld.Task(env_name=task, data=pickle.dumps(data))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m prigo_harness.kinds.metaworld.tasks", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--write", nargs="+", required=True, metavar="SUITE", help="suites whose variations to (re)write")
    for suite in ap.parse_args(argv).write:
        write_variations(suite)
        print(f"wrote {suites_dir() / (suite + '.json')}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
