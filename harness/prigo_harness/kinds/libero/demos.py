"""The LIBERO-style suites' demos: ``--episodes`` scripted-expert demos per task, each from
its own training init state, in the HDF5 layout of :mod:`prigo_harness.training.demos`
(which parses the command and dispatches here through the kind's ``demos`` entry)."""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from ...training.demos import THRESHOLD_FLAGS, scripted_expert, record_expert, task_demos, write_total
from ...vocabulary import CLASS_NAMES


def record_episode(env: Any, init_state: int, noise: float, seed: int) -> dict[str, Any]:
    """Runs the expert once on ``env`` (from :func:`prigo_harness.envs.make`); returns the
    episode's arrays and whether it succeeded."""
    return record_expert(env, scripted_expert(env, noise, seed), seed=seed, init_state=init_state)


def suite_main(args: argparse.Namespace) -> int:
    """LIBERO-style demos: ``--episodes`` per task, each from its own training init state."""
    import h5py
    from tqdm import tqdm

    from ... import envs
    from ...envs.spec import load_suite

    suite = load_suite(args.suite)
    keys = args.tasks if args.tasks else [t.name for t in suite.tasks]
    tasks = [suite.task(int(k) if str(k).isdigit() else k) for k in keys]
    thr = {k: getattr(args, k) for k in THRESHOLD_FLAGS}
    args.out.mkdir(parents=True, exist_ok=True)
    suffix = "" if args.variant == "nominal" else f"_{args.variant}"
    path = args.out / f"{suite.name}{suffix}.hdf5"
    bar = tqdm(total=len(tasks) * args.episodes, desc=f"demos {suite.name}", disable=args.no_progress, file=sys.stderr)
    with h5py.File(path, "a") as f:
        data = f.require_group("data")
        data.attrs["suite"] = suite.name
        data.attrs["variant"] = args.variant
        data.attrs["env_args"] = json.dumps(
            {"env_name": envs.env_id(suite.name), "type": "gymnasium",
             "env_kwargs": {"suite": suite.name, "variant": args.variant, "render": args.render},
             "controller": "OSC_POSE", "control_freq": 20, "step_budget": suite.step_budget}
        )
        data.attrs["label_thresholds"] = json.dumps(thr)
        data.attrs["labels_taxonomy"] = json.dumps(list(CLASS_NAMES))
        data.attrs["labels_from"] = args.labels_from
        for task in tasks:
            env = envs.make(suite.name, task.index, variant=args.variant, render=args.render)
            task_demos(f, env, suite, task, args, thr, record_episode, bar.update)
            env.close()
        write_total(data)
    bar.close()
    print(f"wrote {path}", file=sys.stderr)
    return 0
