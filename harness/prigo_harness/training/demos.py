"""Scripted-expert demonstrations in LIBERO/robomimic-style HDF5, with hard primitive labels.

``python -m prigo_harness demos --suite libero_goal --episodes 50 --out demos/`` writes
``demos/<suite>.hdf5`` (``<suite>_shifted.hdf5`` for the shifted variant)::

    data                       attrs: env_args (JSON), suite, variant, total, label thresholds
    data/demo_<k>              attrs: task, task_index, instruction, init_state, num_samples,
                                      success, noise, seed
    data/demo_<k>/actions      (T, 7) float32   OSC_POSE delta actions, gripper -1 open / +1 close
    data/demo_<k>/obs/<key>    (T, ...)         observation before each action
    data/demo_<k>/states       (T, S) float64   MuJoCo state (time, qpos, qvel) before each action
    data/demo_<k>/rewards      (T,) float32
    data/demo_<k>/dones        (T,) uint8       1 at the final (successful) step
    data/demo_<k>/labels       (T,) uint8       hard primitive label of each action (core)

Only successful episodes are kept (as in LIBERO); a failed attempt is retried from the
next init state. Each demo is written in one go after its episode ends, so an
interrupted run leaves a valid file with every finished demo; rerunning appends.

Default label thresholds (``--trans 0.1 --rot 0.15 --grip 0.5``, in normalized action
units) come from the measured distribution of expert actions (see
``results/primitive_histograms.md``): noise-free holding phases have translation norms
below 0.05 (about 0.09 with the default noise of 0.05 per dimension) while moving phases
run at 0.3 or more (translation-norm quartiles 0.31 / 0.38 / 0.84); wrist corrections
stay near 0.09 (median rotation norm) while deliberate turns run at 0.5 (95th percentile
0.32); gripper commands switch between -1 and +1, a width change of 1.

Example:
    >>> from prigo_harness.training.demos import main
    >>> main(["--suite", "libero_goal", "--tasks", "press_the_button", "--episodes", "1",
    ...       "--out", "/tmp/demos"])  # doctest: +SKIP
    0
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ConfigError, PriGoError

DEFAULT_THRESHOLDS = {"trans": 0.1, "rot": 0.15, "grip": 0.5}


def label_actions(actions: np.ndarray, trans: float, rot: float, grip: float) -> np.ndarray:
    """Hard primitive labels of one trajectory from the native core (imported lazily)."""
    try:
        from ..core import hard_labels
    except ImportError as e:  # the native extension is not built
        raise PriGoError("hard labels need the native core (prigo_harness._core); build it or pass --no-labels") from e
    return np.asarray(hard_labels(actions, trans=trans, rot=rot, grip=grip, gripper="close_positive"), dtype=np.uint8)


def record_episode(env: Any, init_state: int, noise: float, seed: int) -> dict[str, Any]:
    """Runs the expert once; returns the episode's arrays and whether it succeeded."""
    from ..envs.experts import Expert

    obs, info = env.reset(seed=seed, options={"init_state": init_state})
    expert = Expert(env, noise=noise, seed=seed)
    keys = list(obs)
    buf: dict[str, list[Any]] = {"actions": [], "states": [], "rewards": [], "dones": []}
    obs_buf: dict[str, list[np.ndarray]] = {k: [] for k in keys}
    while True:
        for k in keys:
            obs_buf[k].append(obs[k])
        buf["states"].append(env.sim_env.sim.get_state().flatten())
        a = expert.act(obs)
        obs, r, term, trunc, info = env.step(a)
        buf["actions"].append(a)
        buf["rewards"].append(r)
        buf["dones"].append(int(term))
        if term or trunc:
            break
    out = {k: np.asarray(v) for k, v in buf.items()}
    out["obs"] = {k: np.asarray(v) for k, v in obs_buf.items()}
    out["success"] = bool(info["is_success"])
    return out


def chain_segments(env: Any, noise: float, seed: int) -> list[dict[str, Any]]:
    """Runs the subtask experts through the env's chain and cuts the episode at subtask
    boundaries: one demo per completed subtask, with that subtask's instruction (as
    CALVIN trains on single-instruction segments)."""
    from ..envs.experts import Expert

    obs, info = env.reset(seed=seed, options={"init_state": 0})
    expert = Expert(env, noise=noise, seed=seed)
    segments: list[dict[str, Any]] = []
    cur: dict[str, Any] = {"actions": [], "states": [], "rewards": [], "dones": [], "obs": {k: [] for k in obs}}
    task, instruction = info["subtask"], info["instruction"]
    while True:
        for k in obs:
            cur["obs"][k].append(obs[k])
        cur["states"].append(env.sim_env.sim.get_state().flatten())
        a = expert.act(obs)
        obs, r, term, trunc, info = env.step(a)
        cur["actions"].append(a)
        cur["rewards"].append(r)
        finished = r > 0  # a subtask completed on this step
        cur["dones"].append(int(finished))
        if finished:
            seg = {k: np.asarray(v) for k, v in cur.items() if k != "obs"}
            seg["obs"] = {k: np.asarray(v) for k, v in cur["obs"].items()}
            seg.update(task=task, instruction=instruction, success=True)
            segments.append(seg)
            cur = {"actions": [], "states": [], "rewards": [], "dones": [], "obs": {k: [] for k in obs}}
            task, instruction = info["subtask"], info["instruction"]
        if term or trunc:
            return segments


def write_demo(group: Any, ep: dict[str, Any], labels: np.ndarray | None, attrs: dict[str, Any]) -> None:
    """Writes one episode into an (empty) HDF5 group."""
    group.create_dataset("actions", data=ep["actions"].astype(np.float32))
    group.create_dataset("states", data=ep["states"])
    group.create_dataset("rewards", data=ep["rewards"].astype(np.float32))
    group.create_dataset("dones", data=ep["dones"].astype(np.uint8))
    if labels is not None:
        group.create_dataset("labels", data=labels)
    obs = group.create_group("obs")
    for k, v in ep["obs"].items():
        obs.create_dataset(k, data=v, compression="gzip" if v.dtype == np.uint8 else None)
    for k, v in attrs.items():
        group.attrs[k] = v
    group.attrs["num_samples"] = len(ep["actions"])


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(prog="prigo_harness demos", description="Write scripted-expert demonstrations (HDF5).")
    ap.add_argument("--suite", required=True)
    ap.add_argument("--tasks", nargs="*", default=None, help="task names or indices (default: all)")
    ap.add_argument("--episodes", type=int, required=True, help="successful demos per task")
    ap.add_argument("--out", type=Path, required=True, help="output directory")
    ap.add_argument("--variant", default="nominal")
    ap.add_argument("--noise", type=float, default=0.05, help="std of the expert's arm-action noise")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--render", action="store_true", help="also record agentview images (needs MUJOCO_GL)")
    ap.add_argument("--no-labels", action="store_true", help="skip the core's hard labels")
    for k, v in DEFAULT_THRESHOLDS.items():
        ap.add_argument(f"--{k}", type=float, default=v, help=f"label threshold (default {v})")
    ap.add_argument("--no-progress", action="store_true")
    return ap.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``python -m prigo_harness demos``; returns the exit status."""
    args = parse_args(argv)
    import h5py
    from tqdm import tqdm

    from ..envs.gym_env import SuiteEnv
    from ..envs.spec import load_suite

    if args.episodes <= 0:
        raise ConfigError(f"--episodes must be positive, got {args.episodes}")
    if args.suite == "chains":
        return chains_main(args)
    suite = load_suite(args.suite)
    keys = args.tasks if args.tasks else [t.name for t in suite.tasks]
    tasks = [suite.task(int(k) if str(k).isdigit() else k) for k in keys]
    thr = {k: getattr(args, k) for k in DEFAULT_THRESHOLDS}
    args.out.mkdir(parents=True, exist_ok=True)
    suffix = "" if args.variant == "nominal" else f"_{args.variant}"
    path = args.out / f"{suite.name}{suffix}.hdf5"
    bar = tqdm(total=len(tasks) * args.episodes, desc=f"demos {suite.name}", disable=args.no_progress, file=sys.stderr)
    with h5py.File(path, "a") as f:
        data = f.require_group("data")
        data.attrs["suite"] = suite.name
        data.attrs["variant"] = args.variant
        data.attrs["env_args"] = json.dumps(
            {"env_name": f"prigo/{suite.name}-v0", "type": "gymnasium",
             "env_kwargs": {"suite": suite.name, "variant": args.variant, "render": args.render},
             "controller": "OSC_POSE", "control_freq": 20, "step_budget": suite.step_budget}
        )
        data.attrs["label_thresholds"] = json.dumps(thr)
        data.attrs["labels_taxonomy"] = json.dumps(
            ["idle", "grasp", "release", "push", "pull", "rotation", "push+rotation", "pull+rotation"]
        )
        next_id = len([k for k in data if k.startswith("demo_")])
        for task in tasks:
            env = SuiteEnv(suite.name, task.index, variant=args.variant, render=args.render)
            done, attempt = 0, 0
            while done < args.episodes:
                if attempt >= 4 * args.episodes + 10:
                    raise PriGoError(f"expert keeps failing on {task.name!r}: {done} of {attempt} attempts succeeded")
                init = attempt % suite.num_init_states
                seed = args.seed * 100_003 + task.index * 1009 + attempt
                ep = record_episode(env, init, args.noise, seed)
                attempt += 1
                if not ep["success"]:
                    continue
                labels = None if args.no_labels else label_actions(ep["actions"].astype(np.float64), **thr)
                name = f"demo_{next_id}"
                try:
                    write_demo(data.create_group(name), ep, labels, {
                        "task": task.name, "task_index": task.index, "instruction": task.instruction,
                        "init_state": init, "success": True, "noise": args.noise, "seed": seed,
                    })
                except BaseException:
                    del data[name]  # never leave a half-written demo behind
                    raise
                f.flush()
                next_id += 1
                done += 1
                bar.update(1)
            env.close()
        data.attrs["total"] = sum(int(data[k].attrs["num_samples"]) for k in data if k.startswith("demo_"))
    bar.close()
    print(f"wrote {path}", file=sys.stderr)
    return 0


def chains_main(args: argparse.Namespace) -> int:
    """Chain demos: ``--episodes`` chains taken from the end of ``suites/chains.json``
    (evaluation runs the first ones), cut into one demo per completed subtask."""
    import h5py
    from tqdm import tqdm

    from ..envs.chains import ChainEnv, load_chains

    thr = {k: getattr(args, k) for k in DEFAULT_THRESHOLDS}
    args.out.mkdir(parents=True, exist_ok=True)
    suffix = "" if args.variant == "nominal" else f"_{args.variant}"
    path = args.out / f"chains{suffix}.hdf5"
    n = len(load_chains())
    with h5py.File(path, "a") as f:
        data = f.require_group("data")
        data.attrs.update(suite="chains", variant=args.variant, label_thresholds=json.dumps(thr))
        data.attrs["env_args"] = json.dumps({"env_name": "prigo/chains-v0", "type": "gymnasium", "controller": "OSC_POSE", "control_freq": 20})
        next_id = len([k for k in data if k.startswith("demo_")])
        for i in tqdm(range(args.episodes), desc="demos chains", disable=args.no_progress, file=sys.stderr):
            chain = n - 1 - i
            env = ChainEnv(chain, variant=args.variant, render=args.render)
            seed = args.seed * 100_003 + chain
            for seg in chain_segments(env, args.noise, seed):
                labels = None if args.no_labels else label_actions(seg["actions"].astype(np.float64), **thr)
                name = f"demo_{next_id}"
                try:
                    write_demo(data.create_group(name), seg, labels, {
                        "task": seg["task"], "instruction": seg["instruction"], "chain": chain,
                        "init_state": 0, "success": True, "noise": args.noise, "seed": seed,
                    })
                except BaseException:
                    del data[name]
                    raise
                f.flush()
                next_id += 1
            env.close()
        data.attrs["total"] = sum(int(data[k].attrs["num_samples"]) for k in data if k.startswith("demo_"))
    print(f"wrote {path}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
