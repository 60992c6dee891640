"""The chains' demos: scripted-expert chains cut at subtask boundaries into one demo per
completed subtask (as CALVIN trains on single-instruction segments), in the HDF5 layout of
:mod:`prigo_harness.training.demos` (which parses the command and dispatches here)."""

from __future__ import annotations

import argparse
import json
import sys
from collections import Counter
from typing import Any, Sequence

import numpy as np

from ...errors import ConfigError
from ...rollout import Transition, rollout
from ...training.demos import THRESHOLD_FLAGS, Recording, scripted_expert, demo_labels, append_demo, write_total
from ...vocabulary import CHAIN_SUITE, SELECTION_CHAINS


def chain_segments(env: Any, noise: float, seed: int, init_state: int) -> list[dict[str, Any]]:
    """Runs the subtask experts through the env's chain and cuts the episode at subtask
    boundaries (the steps whose reward is positive): one demo per completed subtask,
    with that subtask's instruction (as CALVIN trains on single-instruction segments)."""
    chain = env.unwrapped
    segments: list[dict[str, Any]] = []
    cur = Recording()
    task = instruction = ""
    expert = scripted_expert(env, noise, seed)

    def before(obs: dict[str, np.ndarray], action: np.ndarray) -> None:
        nonlocal task, instruction
        if not cur.actions:  # a segment starts: the subtask the env poses now
            task, instruction = chain.current.name, chain.instruction()
        cur.before(env, obs, action, expert.intended)

    def after(t: Transition) -> None:
        nonlocal cur
        finished = t.reward > 0  # a subtask completed on this step
        cur.after(t.reward, finished)
        if finished:
            seg = cur.arrays()
            seg.update(task=task, instruction=instruction, success=True)
            segments.append(seg)
            cur = Recording()

    rollout(env, expert, seed=seed, init_state=init_state, before_step=before, on_step=after)
    return segments


def demo_chains(chains: Sequence[Sequence[str]], n: int) -> list[int]:
    """The ``n`` chains the demos are cut from, in recording order. The pool is every chain
    after the selection chains; first come, walking back from the last chain, the pool's
    chains that hold a rare subtask (one the pool holds less than half as often as the
    mean subtask), then the other chains from the end.

    Why: valid random chains seldom hold the subtasks that need another one first
    (closing the drawer, placing a block in it, moving the slider back): the last 200
    chains held 1-10 demos of each, against 40-60 of the common ones. Taking the chains
    that hold them first gives them every demo the pool has (22-40 each), and the common
    subtasks still come with them (four of each such chain's five).
    """
    pool = list(range(len(chains) - 1, SELECTION_CHAINS.stop - 1, -1))
    counts = Counter(t for c in pool for t in chains[c])
    mean = sum(counts.values()) / max(len(counts), 1)
    rare = {t for t, k in counts.items() if k < mean / 2}
    first = [c for c in pool if rare.intersection(chains[c])]
    taken = set(first)
    return (first + [c for c in pool if c not in taken])[:n]


def chains_main(args: argparse.Namespace) -> int:
    """Chain demos: ``--episodes`` chains of ``suites/chains.json`` after its evaluation and
    selection chains (:func:`demo_chains`), each from its own training init state of the
    scene (evaluation starts every chain from init state 0), cut into one demo per
    completed subtask."""
    import h5py
    from tqdm import tqdm

    from ... import envs
    from .env import load_chains

    thr = {k: getattr(args, k) for k in THRESHOLD_FLAGS}
    args.out.mkdir(parents=True, exist_ok=True)
    suffix = "" if args.variant == "nominal" else f"_{args.variant}"
    path = args.out / f"{CHAIN_SUITE}{suffix}.hdf5"
    chains = load_chains()
    n = len(chains)
    if not 1 <= args.episodes <= n - SELECTION_CHAINS.stop:
        raise ConfigError(f"chain demos come from the last {n - SELECTION_CHAINS.stop} chains (before them, "
                          f"chains {SELECTION_CHAINS.start}-{SELECTION_CHAINS.stop - 1} select checkpoints); got --episodes {args.episodes}")
    with h5py.File(path, "a") as f:
        data = f.require_group("data")
        data.attrs.update(suite=CHAIN_SUITE, variant=args.variant, label_thresholds=json.dumps(thr), labels_from=args.labels_from)
        data.attrs["env_args"] = json.dumps({"env_name": envs.env_id(CHAIN_SUITE), "type": "gymnasium",
                                             "controller": "OSC_POSE", "control_freq": 20})
        order = demo_chains(chains, args.episodes)
        for i in tqdm(range(args.episodes), desc=f"demos {CHAIN_SUITE}", disable=args.no_progress, file=sys.stderr):
            chain, init = order[i], args.first_init_state + i
            env = envs.make(CHAIN_SUITE, chain=chain, variant=args.variant, render=args.render)
            seed = args.seed * 100_003 + chain
            for seg in chain_segments(env, args.noise, seed, init):
                append_demo(f, seg, demo_labels(args, seg, thr), {
                    "task": seg["task"], "instruction": seg["instruction"], "chain": chain,
                    "init_state": init, "success": True, "noise": args.noise, "seed": seed,
                })
            env.close()
        write_total(data)
    print(f"wrote {path}", file=sys.stderr)
    return 0
