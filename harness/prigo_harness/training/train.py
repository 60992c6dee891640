"""Training the reference policies and PANets in Rust from HDF5 demonstrations.

Commands (``python -m prigo_harness <command> --help``):

* ``train-policy --suite S --kind diffusion|flow --demos DIR --out FILE``
* ``train-panet --suite S --taxonomy full|no_push_pull|no_hybrid --demos DIR --out FILE``

(``build-reference``, the whole rebuild, is :mod:`prigo_harness.training.build_reference`.)

The HDF5 files are read here with h5py (:mod:`~prigo_harness.training.demos` writes them);
the arrays go to :func:`prigo_harness._core.train_policy` / ``train_panet``, which run the
whole loop.

Example (two demos, then two training steps of the shipped FP architecture, ~10 s):
    >>> import tempfile
    >>> from prigo_harness.policies import checkpoints
    >>> from prigo_harness.training import demos
    >>> from prigo_harness.training.train import main_policy, read_demos
    >>> d = tempfile.mkdtemp()
    >>> demos.main(["--suite", "libero_goal", "--tasks", "press_the_button", "--episodes", "2",
    ...             "--out", d, "--no-progress"])
    0
    >>> read_demos(f"{d}/libero_goal.hdf5").episode_ends
    [56, 111]
    >>> main_policy(["--suite", "libero_goal", "--kind", "flow", "--demos", d, "--out", f"{d}/fp",
    ...              "--steps", "2", "--no-progress"])
    0
    >>> t = checkpoints.meta(checkpoints.load_policy(f"{d}/fp.json"))["training"]
    >>> t["steps"], t["batch_size"]
    (2, 64)
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Optional, Sequence

import numpy as np

from .. import _core
from ..cli import command_parser
from ..errors import CheckpointError, ConfigError
from ..policies.checkpoints import meta
from ..policies.obs import FLAT_KEY, PROPRIO_DIM, PROPRIO_KEYS, state_vectors
from ..vocabulary import ALL_SUITES, DEFAULT_THRESHOLDS, LABEL_SOURCE_KEYS, LABEL_SOURCES, POLICIES, TAXONOMIES, check_names

#: The core's policy kinds and the names of their checkpoints (``dp``, ``fp``).
KINDS = dict(zip(("diffusion", "flow"), POLICIES))
#: Training defaults of the shipped checkpoints (see results/reference.md).
POLICY_STEPS = 4000
PANET_STEPS = 1000
PANET_LR = 1e-3
#: Steps around each grasp / release that PANets learning demos label with it (Eq. 2 makes
#: them single-step events; see results/reference.md). build-reference's PANets of the
#: oracle-arm episodes use none: the oracle labels single steps.
PANET_EVENT_WINDOW = 2
#: Demos per task the shipped PANets learn from (the policies: build-reference --episodes).
PANET_EPISODES = 40
#: Optimizer steps between two saves of a run's resumable state (:func:`state_path`).
STATE_EVERY = 250


@dataclass
class DemoArrays:
    """All demos of one file, concatenated: N x D states, N x A actions."""

    suite: str
    obs: np.ndarray
    actions: np.ndarray
    episode_ends: list[int]
    instructions: list[str]
    tasks: list[str]
    thresholds: tuple[float, float, float]
    source: str
    #: Std of the expert's arm-action noise of each episode (0 when not recorded).
    noise: list[float]
    #: The actions the PANet's hard labels come from (N x A): the expert's intended
    #: actions where the file has them and ``labels_from`` is ``intended``, else ``actions``.
    label_actions: np.ndarray
    labels_from: str
    #: The core's action layout preset of the actions (the file's ``action_layout``).
    layout: str = "libero"
    #: The init state each episode started from (``None``: not recorded, older files).
    init_states: list = field(default_factory=list)
    #: The chain each episode was cut from (chains suite; ``None`` elsewhere).
    chains: list = field(default_factory=list)
    #: Which actions ``actions`` holds: the ``executed`` ones (noise included) or the
    #: expert's ``intended`` ones at the states the noisy execution reached (DART).
    actions_from: str = "executed"

    def with_actions(self, source: str) -> "DemoArrays":
        """These demos with the policy targets taken from ``source``: ``executed`` (noise
        included, as read) or ``intended``. Learning the intended action at the states that
        noisy execution reached teaches the policy to correct the deviations it will make,
        without learning the noise itself (Laskey et al.'s DART)."""
        check_names("action source", [source], LABEL_SOURCES)
        if source == self.actions_from:
            return self
        if source == "executed" or self.labels_from != "intended":
            raise ConfigError(f"{self.source}: the {source} actions were not read (labels_from {self.labels_from!r})")
        return dataclasses.replace(self, actions=self.label_actions, actions_from=source)

    def training_states(self) -> dict[str, Any]:
        """What a checkpoint learned from: per task, the sorted init states of its episodes,
        and the chains (chains suite); ``recorded`` is false when an episode lacks its state."""
        per_task: dict[str, set[int]] = {}
        for task, init in zip(self.tasks, self.init_states):
            if init is not None:
                per_task.setdefault(task, set()).add(int(init))
        return {"recorded": bool(self.init_states) and all(i is not None for i in self.init_states),
                "init_states": {t: sorted(v) for t, v in sorted(per_task.items())},
                "chains": sorted({int(c) for c in self.chains if c is not None})}

    def info(self) -> str:
        # Meta-World's demos (the only non-LIBERO layout) store the flat observation.
        keys = [FLAT_KEY] if self.layout != "libero" else [*PROPRIO_KEYS, "object_state"]
        return json.dumps({"suite": self.suite, "source": self.source, "obs_keys": keys,
                           "episodes": len(self.episode_ends), "tasks": sorted(set(self.tasks)),
                           "labels_from": self.labels_from, "actions_from": self.actions_from,
                           "training_states": self.training_states()})


def concat_demos(parts: Sequence[DemoArrays]) -> DemoArrays:
    """Several demo files' arrays as one (scripted demos and DAgger rounds: ``--extra-demos``);
    they must agree on suite, thresholds, layout and label source."""
    first = parts[0]
    for d in parts[1:]:
        for k in ("suite", "thresholds", "layout", "labels_from", "actions_from"):
            if getattr(d, k) != getattr(first, k):
                raise ConfigError(f"{d.source} and {first.source} differ in {k}: {getattr(d, k)!r} vs {getattr(first, k)!r}")
    width = max(d.obs.shape[1] for d in parts)
    if any(d.obs.shape[1] != width for d in parts):
        raise ConfigError(f"demo files with different observation widths: {[d.obs.shape[1] for d in parts]}")
    ends, offset = [], 0
    for d in parts:
        ends += [e + offset for e in d.episode_ends]
        offset += len(d.actions)
    cat = lambda k: [x for d in parts for x in getattr(d, k)]  # noqa: E731
    return dataclasses.replace(
        first, obs=np.concatenate([d.obs for d in parts]), actions=np.concatenate([d.actions for d in parts]), episode_ends=ends,
        instructions=cat("instructions"), tasks=cat("tasks"), noise=cat("noise"), init_states=cat("init_states"), chains=cat("chains"),
        label_actions=np.concatenate([d.label_actions for d in parts]), source=" + ".join(d.source for d in parts))


def policy_demos(path: Path, per_task: Optional[int], actions_from: str, extra: Sequence[Path] = ()) -> DemoArrays:
    """What a policy learns: the demos of ``path`` (at most ``per_task`` per task) and every
    episode of each ``extra`` file (DAgger rounds: their actions are the expert's), with the
    targets taken from ``actions_from`` (``executed`` or ``intended``)."""
    source = "intended" if actions_from == "intended" else None
    d = read_demos(path, per_task, source).with_actions(actions_from)
    if not extra:
        return d
    return concat_demos([d, *(read_demos(Path(p), None, source).with_actions(actions_from) for p in extra)])


def check_training_states(d: DemoArrays) -> None:
    """A ConfigError unless every episode of ``d`` started from a training init state: a
    file recorded on calibration or evaluation states (``panet-dagger --first-init-state 50``
    measures on them) is never learned from."""
    from ..envs.spec import load_suite
    from ..suite_kinds import kind_of

    if kind_of(d.suite).chained or d.layout != "libero":
        return
    spec = load_suite(d.suite)
    bad = sorted({int(i) for i in d.init_states if i is not None and spec.role_of(int(i)) != "training"})
    if bad or any(i is None for i in d.init_states):
        raise ConfigError(f"{d.source}: episodes from non-training init states {bad[:5] or '(not recorded)'}: "
                          "a network learns from training states only")


def demo_file(demos: Path, suite: str) -> Path:
    p = demos if demos.suffix == ".hdf5" else demos / f"{suite}.hdf5"
    if not p.is_file():
        raise CheckpointError(f"no demonstrations at {p}; write them with `python -m prigo_harness demos --suite {suite} ...`")
    return p


def read_demos(path: Path, episodes_per_task: Optional[int] = None, labels_from: Optional[str] = None) -> DemoArrays:
    """Reads a ``demos.py`` HDF5 file (demos in index order, at most
    ``episodes_per_task`` of each task). ``labels_from`` (default: the file's own
    ``labels_from`` attribute, ``executed`` for files that predate it) picks the actions
    that the PANet labels come from."""
    import h5py

    if labels_from is not None:
        check_names("label source", [labels_from], LABEL_SOURCES)
    raw, acts, label_acts, ends, instr, tasks, noise = [], [], [], [], [], [], []
    inits: list[Optional[int]] = []
    chains: list[Optional[int]] = []
    per_task: dict[str, int] = {}
    try:
        with h5py.File(path, "r") as f:
            data = f["data"]
            raw_thr = data.attrs.get("label_thresholds")  # absent in files not written by demos.py
            thr = DEFAULT_THRESHOLDS._asdict() if raw_thr is None else json.loads(raw_thr)
            suite = str(data.attrs.get("suite", Path(path).stem))
            source = labels_from or str(data.attrs.get("labels_from", "executed"))
            layout = str(data.attrs.get("action_layout", "libero"))
            names = sorted((k for k in data if k.startswith("demo_")), key=lambda k: int(k.split("_")[1]))
            for k in names:
                g = data[k]
                task = str(g.attrs["task"])
                if episodes_per_task is not None and per_task.get(task, 0) >= episodes_per_task:
                    continue
                per_task[task] = per_task.get(task, 0) + 1
                keys = (FLAT_KEY,) if FLAT_KEY in g["obs"] else (*PROPRIO_KEYS, "object_state")
                raw.append({k: np.asarray(g["obs"][k]) for k in keys})
                acts.append(np.asarray(g["actions"], dtype=np.float64))
                if LABEL_SOURCE_KEYS[source] not in g:
                    raise ConfigError(f"{path}:{k} has no intended_actions (written before they were recorded); "
                                      "rewrite the demos or pass --labels-from executed")
                label_acts.append(np.asarray(g[LABEL_SOURCE_KEYS[source]], dtype=np.float64))
                ends.append(sum(len(a) for a in acts))
                instr.append(str(g.attrs["instruction"]))
                tasks.append(task)
                noise.append(float(g.attrs.get("noise", 0.0)))
                inits.append(int(g.attrs["init_state"]) if "init_state" in g.attrs else None)
                chains.append(int(g.attrs["chain"]) if "chain" in g.attrs else None)
    except (OSError, KeyError) as e:
        raise CheckpointError(f"cannot read demonstrations {path}: {e}") from e
    if not raw:
        raise ConfigError(f"{path} holds no demonstrations")
    # Tasks of a suite may hold different numbers of objects: pad to the widest.
    object_dim = max(r["object_state"].shape[1] if "object_state" in r else r[FLAT_KEY].shape[1] - PROPRIO_DIM for r in raw)
    obs = [state_vectors(r, object_dim) for r in raw]
    return DemoArrays(suite, np.concatenate(obs), np.concatenate(acts), ends, instr, tasks,
                      (float(thr["trans"]), float(thr["rot"]), float(thr["grip"])), str(path), noise,
                      np.concatenate(label_acts), source, layout, inits, chains)


def layout_config(layout: str) -> dict:
    """The PANet config override that sets a layout preset (the config's default is LIBERO's)."""
    lay = _core.ActionLayout.preset(layout)
    return {"layout": {"dim": lay.dim, "translation": list(lay.translation), "gripper": lay.gripper, "forward": lay.forward,
                       "rotation": None if lay.rotation is None else list(lay.rotation), "gripper_convention": lay.gripper_convention}}


#: ``--gemm-kernels``: what it does, for every command that trains.
GEMM_KERNELS_HELP = ("train on gemm's kernels instead of the AVX-512 GEMM (nn/gemm_wide.rs) where the CPU has AVX-512F: "
                     "as every checkpoint before 2026-12-22 was trained, to retrain one bit for bit (slower)")


def progress_bar(total: int, desc: str, enabled: bool = True) -> tuple[Callable[[int, float], None], Callable[[], None]]:
    """A tqdm bar fed by the Rust progress callback (step, mean loss)."""
    from tqdm import tqdm

    bar = tqdm(total=total, desc=desc, disable=not enabled, file=sys.stderr, dynamic_ncols=True)
    last = [0]

    def update(step: int, loss: float) -> None:
        bar.update(step - last[0])
        last[0] = step
        bar.set_postfix(loss=f"{loss:.4f}")

    return update, bar.close


def state_path(out: Path) -> Path:
    """The resumable state of the training run writing checkpoint ``out``: a killed run
    started again with the same arguments goes on from its last saved step, to the
    weights an uninterrupted run gets (tested); removed when the run finishes."""
    return Path(out).with_suffix(".state.safetensors")


def snapshot_dir(out: Path) -> Path:
    """Where ``--snapshot-every`` puts the EMA checkpoints ``step_<k>`` of a policy run."""
    return Path(out).with_suffix(".snapshots")


def train_policy(d: DemoArrays, kind: str, out: Path, *, steps: int = POLICY_STEPS, batch_size: int = 64, lr: float = 1e-3,
                 seed: int = 0, f16: bool = True, config: Optional[dict] = None, progress: bool = True,
                 state_every: int = STATE_EVERY, snapshot_every: int = 0, wide_gemms: bool = True) -> Any:
    if kind not in KINDS:
        raise ConfigError(f"unknown policy kind {kind!r}; valid: {', '.join(KINDS)}")
    update, close = progress_bar(steps, f"{KINDS[kind]} {d.suite}", progress)
    try:
        return _core.train_policy(d.obs, d.actions, d.episode_ends, d.instructions, kind=kind, out=str(out), steps=steps,
                                  batch_size=batch_size, lr=lr, seed=seed, f16=f16, progress=update, info=d.info(),
                                  config=json.dumps(config) if config else None, state=str(state_path(out)),
                                  state_every=state_every, snapshot_every=snapshot_every,
                                  snapshot_dir=str(snapshot_dir(out)) if snapshot_every else None, wide_gemms=wide_gemms)
    finally:
        close()


def train_panet(d: DemoArrays, taxonomy: str, out: Path, *, steps: int = PANET_STEPS, batch_size: int = 128, lr: float = PANET_LR,
                seed: int = 0, f16: bool = True, config: Optional[dict] = None, class_weight_power: float = 0.0,
                event_window: int = 0, progress: bool = True, wide_gemms: bool = True) -> Any:
    update, close = progress_bar(steps, f"panet_{taxonomy} {d.suite}", progress)
    if d.layout != "libero":
        config = {**layout_config(d.layout), **(config or {})}
    try:
        return _core.train_panet(d.obs, d.label_actions, d.episode_ends, d.instructions, out=str(out), thresholds=d.thresholds,
                                 taxonomy=taxonomy, steps=steps, batch_size=batch_size, lr=lr, seed=seed, f16=f16,
                                 class_weight_power=class_weight_power, event_window=event_window, progress=update,
                                 info=json.dumps({**json.loads(d.info()), "event_window": event_window}),
                                 config=json.dumps(config) if config else None, state=str(state_path(out)), state_every=STATE_EVERY,
                                 wide_gemms=wide_gemms)
    finally:
        close()


def _common(ap: argparse.ArgumentParser, steps: int, lr: float, batch: int) -> None:
    ap.add_argument("--suite", required=True, choices=ALL_SUITES)
    ap.add_argument("--demos", type=Path, default=Path("demos"), help="directory with <suite>.hdf5, or the file")
    ap.add_argument("--out", type=Path, required=True, help="checkpoint path (<stem>.json + <stem>.safetensors)")
    ap.add_argument("--episodes-per-task", type=int, default=None)
    ap.add_argument("--steps", type=int, default=steps)
    ap.add_argument("--batch-size", type=int, default=batch)
    ap.add_argument("--lr", type=float, default=lr)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--f32", action="store_true", help="store f32 weights (default f16)")
    ap.add_argument("--config", type=json.loads, default=None, help="JSON object overriding the network config")
    ap.add_argument("--no-progress", action="store_true")
    ap.add_argument("--gemm-kernels", action="store_true", help=GEMM_KERNELS_HELP)


def _report_losses(model: Any) -> None:
    t = meta(model)["training"]
    log = t["losses"]
    print(f"trained {t['steps']} steps in {t['seconds']:.1f} s; loss {log[0]['loss']:.4f} -> {log[-1]['loss']:.4f}", file=sys.stderr)


def main_policy(argv: Optional[Sequence[str]] = None) -> int:
    """``train-policy``."""
    ap = command_parser("train-policy", "Train a reference DP or FP policy in Rust.")
    ap.add_argument("--kind", required=True, choices=list(KINDS))
    ap.add_argument("--actions-from", choices=LABEL_SOURCES, default="executed",
                    help="learn the executed actions (default) or the expert's intended ones at the visited states (DART)")
    ap.add_argument("--extra-demos", type=Path, nargs="*", default=[],
                    help="more demo files learned in full, e.g. DAgger's rounds (python -m prigo_harness dagger)")
    ap.add_argument("--snapshot-every", type=int, default=0,
                    help="also save the EMA weights every N steps as <out>.snapshots/step_<N> (learning curves, selection)")
    _common(ap, POLICY_STEPS, 1e-3, 64)
    a = ap.parse_args(argv)
    if a.snapshot_every < 0:
        raise ConfigError(f"--snapshot-every must be >= 0, got {a.snapshot_every}")
    d = policy_demos(demo_file(a.demos, a.suite), a.episodes_per_task, a.actions_from, a.extra_demos)
    p = train_policy(d, a.kind, a.out, steps=a.steps, batch_size=a.batch_size, lr=a.lr, seed=a.seed, f16=not a.f32,
                     config=a.config, progress=not a.no_progress, snapshot_every=a.snapshot_every, wide_gemms=not a.gemm_kernels)
    _report_losses(p)
    return 0


def main_panet(argv: Optional[Sequence[str]] = None) -> int:
    """``train-panet``."""
    ap = command_parser("train-panet", "Train a PANet primitive classifier in Rust.")
    ap.add_argument("--taxonomy", default="full", choices=TAXONOMIES)
    ap.add_argument("--class-weight-power", type=float, default=0.0)
    ap.add_argument("--event-window", type=int, default=PANET_EVENT_WINDOW,
                    help="also label the N steps before and after each grasp / release with it (0: Eq. 2 as it is)")
    ap.add_argument("--labels-from", choices=LABEL_SOURCES, default=None,
                    help="label the intended or the executed actions (default: the demo file's labels_from)")
    ap.add_argument("--extra-demos", type=Path, nargs="*", default=[],
                    help="more demo files learned in full: DAgger's rounds, panet-dagger's oracle-labelled episodes")
    _common(ap, PANET_STEPS, PANET_LR, 128)
    a = ap.parse_args(argv)
    d = read_demos(demo_file(a.demos, a.suite), a.episodes_per_task, a.labels_from)
    if a.extra_demos:
        extra = [read_demos(Path(p), None, d.labels_from) for p in a.extra_demos]
        for e in extra:
            check_training_states(e)
        d = concat_demos([d, *extra])
    p = train_panet(d, a.taxonomy, a.out, steps=a.steps, batch_size=a.batch_size, lr=a.lr, seed=a.seed, f16=not a.f32,
                    config=a.config, class_weight_power=a.class_weight_power, event_window=a.event_window,
                    progress=not a.no_progress, wide_gemms=not a.gemm_kernels)
    _report_losses(p)
    ev = meta(p)["training"]["eval"]
    print(f"held-out accuracy {ev['accuracy']:.3f} on {ev['n']} steps", file=sys.stderr)
    return 0

