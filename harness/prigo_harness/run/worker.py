"""One episode (or one chain) of one arm, run inside a worker process.

A :class:`Worker` loads each checkpoint once, builds each guidance once and keeps one
env per (suite, task); :meth:`Worker.run` turns an
:class:`~prigo_harness.run.episodes.EpisodeKey` into a record (the schema is the core's,
``rust/core/src/report/records.rs``). An exception inside an episode becomes an error
record with its traceback.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import time
import traceback
from concurrent.futures import ProcessPoolExecutor
from typing import Any, Callable, Dict, Optional, Tuple

import gymnasium as gym
import numpy as np

from .. import envs, method
from ..policies.factory import make_policy
from ..policies.native import NativeChunkPolicy, NativePredictor, check_compatible, executed_classes
from ..policies.oracle import OraclePredictor
from ..policies.placebo import PlaceboTarget
from ..policies.wrapper import PrimitiveGuidanceWrapper
from ..rollout import Transition, rollout
from ..suite_kinds import kind_of
from ..vocabulary import DEFAULT_THRESHOLDS, GUIDED_ARMS, Thresholds
from .config import RunConfig
from .episodes import EpisodeKey


#: Worker processes an episode may take down before it is recorded as an error (a
#: "poison" episode); the pool and the Ray executor both stop retrying it there.
MAX_LOSSES = 2


def lost_record(key: EpisodeKey, detail: str) -> Dict[str, Any]:
    """The error record of an episode whose worker process kept dying under it."""
    rec: Dict[str, Any] = {
        "error": {"type": "WorkerLost", "message": f"the worker process died {MAX_LOSSES} times running this episode",
                  "traceback": detail[-4000:]}
    }
    rec.update(key.as_dict())
    rec["wall_s"] = 0.0
    return rec


class Worker:
    """Per-process state: loaded models, built guidance and open envs."""

    def __init__(self, cfg: RunConfig, checkpoints: Optional[str] = None) -> None:
        from ..policies import checkpoints as ckpt  # the native extension; loaded in the worker, not at import

        self.cfg = cfg
        self._ckpt = ckpt
        self.root = checkpoints
        self._policies: Dict[Tuple[str, str], NativeChunkPolicy] = {}
        self._panets: Dict[Tuple[str, str], NativePredictor] = {}
        self._guidance: Dict[Tuple[str, str, str], method.Guidance] = {}
        self._envs: Dict[Tuple[str, int], gym.Env] = {}
        self._scratch: Dict[Tuple[str, int], gym.Env] = {}
        self.fixed: Any = None

    def policy(self, suite: str, name: str) -> NativeChunkPolicy:
        if (suite, name) not in self._policies:
            # A served one keeps one connection (one session) per worker.
            self._policies[(suite, name)] = make_policy(suite, name, servers=self.cfg.server_map, root=self.root,
                                                        dp_sampler=self.cfg.dp_sampler)
        return self._policies[(suite, name)]

    def panet(self, suite: str, taxonomy: str) -> NativePredictor:
        if (suite, taxonomy) not in self._panets:
            self._panets[(suite, taxonomy)] = NativePredictor(self._ckpt.load_panet(suite, taxonomy, root=self.root))
        return self._panets[(suite, taxonomy)]

    def guidance(self, policy: str, suite: str, taxonomy: str) -> method.Guidance:
        """Built once per (policy, suite, taxonomy): a policy may have its own settings (a
        guidance profile), and the calibrated scores use that PANet's thresholds."""
        if (policy, suite, taxonomy) not in self._guidance:
            thresholds = Thresholds(*self.panet(suite, taxonomy).model.thresholds)
            self._guidance[(policy, suite, taxonomy)] = self.cfg.guidance_for(policy).build(taxonomy, thresholds, kind_of(suite).layout)
        return self._guidance[(policy, suite, taxonomy)]

    def env(self, key: EpisodeKey, cache: Optional[Dict[Tuple[str, int], gym.Env]] = None) -> Tuple[gym.Env, bool]:
        """The episode's env (or, with the scratch cache, the oracle's look-ahead copy of
        it, which nobody observes: no cameras), and whether the caller owns (and closes) it."""
        scratch = cache is not None
        cache = self._envs if cache is None else cache
        kwargs: Dict[str, Any] = {"stepping": self.cfg.stepping, "step_budget": self.cfg.step_budget, "variant": self.cfg.variant}
        if self.cfg.cameras and not scratch:
            kwargs.update(cameras=self.cfg.cameras, image_size=self.cfg.image_size)
        if kind_of(key.suite).chained:
            # A chain env is bound to its chain; chains are not revisited, so no cache.
            return envs.make(key.suite, chain=key.chain, **kwargs), True
        if (key.suite, key.task) not in cache:
            cache[(key.suite, key.task)] = envs.make(key.suite, task=key.task, **kwargs)
        return cache[(key.suite, key.task)], False

    def run(self, key: EpisodeKey, tap: Optional[Callable[[gym.Env], gym.Env]] = None) -> Dict[str, Any]:
        """The episode's record. ``tap`` (replays only, :mod:`prigo_harness.report.replay`)
        wraps the env the policy steps, e.g. with a camera; the oracle's look-ahead and
        everything else see the env itself."""
        t0 = time.perf_counter()
        try:
            rec = self._episode(key, tap)
        except Exception as e:  # recorded, and the run goes on
            rec = {"error": {"type": type(e).__name__, "message": str(e), "traceback": traceback.format_exc()}}
        rec.update(key.as_dict())
        rec["wall_s"] = round(time.perf_counter() - t0, 3)
        return rec

    def _episode(self, key: EpisodeKey, tap: Optional[Callable[[gym.Env], gym.Env]] = None) -> Dict[str, Any]:
        policy = self.policy(key.suite, key.policy)
        guided = key.arm in GUIDED_ARMS
        panet = self.panet(key.suite, key.taxonomy) if guided else None
        thresholds = Thresholds(*panet.model.thresholds) if panet else DEFAULT_THRESHOLDS
        guidance = self.guidance(key.policy, key.suite, key.taxonomy) if guided else None
        if guided:
            check_compatible(policy, panet, guidance)
        env, owned = self.env(key)
        scratch, scratch_owned = self.env(key, self._scratch) if key.arm == "oracle" else (None, False)
        try:
            target: Any = panet
            fixed: Any = None  # a target other than PANet's, which PANet predicts beside
            kind = kind_of(key.suite)
            if scratch is not None:
                # The kind's expert looked ahead in a copy of the env (Meta-World: its scripted policy).
                cls = kind.load(kind.oracle)
                fixed = OracleTarget(cls(env, scratch, policy.horizon, key.taxonomy, thresholds,
                                         self.cfg.oracle_smoothing, self.cfg.oracle_flip, seed=key.env_seed), panet)
            elif key.arm == "placebo":
                fixed = PlaceboTarget(panet, policy.horizon, kind.layout, self.cfg.oracle_smoothing, seed=key.env_seed)
            target = fixed or panet
            # The episode's fixed target, for a tap that reads it (``panet-dagger`` records
            # the oracle's look-ahead beside each step).
            self.fixed = fixed
            stepped = env if tap is None else tap(env)
            w = PrimitiveGuidanceWrapper(stepped, policy, target, guidance, self.cfg.n_action_steps, thresholds=thresholds)
            stats = ChunkStats(confusion=key.arm == "pg" and key.taxonomy == "full", fixed=fixed, fixed_name=key.arm)
            out = rollout(w, seed=key.env_seed, init_state=key.init_state, on_step=stats.add)
            rec = stats.record()
            warnings = out.info.get("mujoco_warnings")  # MuJoCo's warnings of the episode, name -> count
            if warnings:
                rec["mujoco_warnings"] = {str(k): int(v) for k, v in warnings.items()}
            rec[kind.outcome] = int(out.info["subtasks_done"]) if kind.chained else out.success
            return rec
        finally:
            if owned:
                env.close()
            if scratch_owned:
                scratch.close()

    def close(self) -> None:
        for e in [*self._envs.values(), *self._scratch.values()]:
            e.close()


class OracleTarget:
    """The oracle arm's predictor: the oracle's target guides; PANet still predicts on the
    same observations, so the record holds both (PANet's accuracy on visited states)."""

    def __init__(self, oracle: OraclePredictor, panet: NativePredictor) -> None:
        self.oracle, self.panet = oracle, panet
        self.taxonomy = oracle.taxonomy
        self.last_panet: Optional[np.ndarray] = None

    def reset(self, obs: Any) -> None:
        self.oracle.reset(obs)
        self.panet.reset(obs)

    def observe(self, obs: Any) -> None:
        self.panet.observe(obs)

    def predict(self, obs: Any, instruction: str) -> np.ndarray:
        self.last_panet = self.panet.predict(obs, instruction)
        return self.oracle.predict(obs, instruction)


class ChunkStats:
    """Per-episode statistics from the wrapper's chunk infos: hard-label histogram and
    timeline, PANet's argmax (and its confusion against the executed labels, full
    taxonomy only), sampling time, the guidance loss before and after each update, what
    the step rule did (shrunk / rejected steps, step length), the soft distribution's
    entropy and the first chunk's executed actions. With a ``fixed`` target (the oracle's
    or the placebo's) the timeline holds its class under ``fixed_name`` and PANet's
    argmax on the same states."""

    def __init__(self, confusion: bool, fixed: Any = None, fixed_name: str = "oracle") -> None:
        self.confusion = np.zeros((8, 8), dtype=np.int64) if confusion else None
        self.fixed, self.fixed_name = fixed, fixed_name
        self.hist = np.zeros(8, dtype=np.int64)
        self.timeline: Dict[str, list] = {"labels": [], "panet": []}
        if fixed is not None:
            self.timeline[fixed_name] = []
        self.ms: list = []
        self.before: list = []
        self.after: list = []
        self.guided_steps = 0
        self.loss_rises = 0
        self.shrunk = 0
        self.rejected = 0
        self.step_len: list = []
        self.entropy: list = []
        self.first_chunk: Optional[list] = None
        self.steps = 0

    def add(self, t: Transition) -> None:
        info = t.info
        labels = info["labels"]
        self.steps += len(labels)
        self.ms.append(info["sample_ms"])
        self.hist += np.bincount(labels, minlength=8)
        self.timeline["labels"] += labels.tolist()
        if self.confusion is not None:
            pred = executed_classes(info["panet"], len(labels))
            np.add.at(self.confusion, (labels, pred), 1)
            self.timeline["panet"] += pred.tolist()
        if self.fixed is not None:
            # The target's class per executed position, and PANet's on the same states.
            self.timeline[self.fixed_name] += np.argmax(info["panet"], axis=-1)[: len(labels)].tolist()
            self.timeline["panet"] += executed_classes(self.fixed.last_panet, len(labels)).tolist()
        if self.first_chunk is None:
            self.first_chunk = np.asarray(info["executed_actions"], dtype=np.float64).tolist()
        if "soft_entropy" in info:
            self.entropy.append(info["soft_entropy"])
        g = info["guidance"]
        if "halvings" in g:
            # Batch-averaged per guided step: > 0 where the (single) element was halved.
            self.shrunk += int(np.sum((np.asarray(g["halvings"]) > 0) & (np.asarray(g["rejected"]) == 0)))
            self.rejected += int(np.sum(np.asarray(g["rejected"]) > 0))
            self.step_len.append(float(np.mean(g["step_len"])))
        if "loss_before" in g:
            self.before.append(float(np.mean(g["loss_before"])))
        if "loss_after" in g:
            self.after.append(float(np.mean(g["loss_after"])))
            # One value per guided denoising step of this chunk.
            self.guided_steps += int(np.size(g["loss_after"]))
            self.loss_rises += int(np.sum(np.asarray(g["loss_after"]) > np.asarray(g["loss_before"])))

    def record(self) -> Dict[str, Any]:
        rec: Dict[str, Any] = {
            "steps": self.steps,
            "chunks": len(self.ms),
            "sample_ms": float(np.mean(self.ms)),
            "label_hist": self.hist.tolist(),
            "timeline": self.timeline,
        }
        if self.confusion is not None:
            rec["confusion"] = self.confusion.tolist()
        if self.before:
            rec["loss_before"] = float(np.mean(self.before))
        if self.after:
            rec["loss_after"] = float(np.mean(self.after))
            rec["guided_steps"] = self.guided_steps
            rec["loss_rises"] = self.loss_rises
        if self.step_len:
            rec["steps_shrunk"] = self.shrunk
            rec["steps_rejected"] = self.rejected
            rec["step_len"] = float(np.mean(self.step_len))
        if self.entropy:
            rec["soft_entropy"] = float(np.mean(self.entropy))
        if self.first_chunk is not None:
            rec["first_chunk"] = self.first_chunk
        return rec


# --------------------------------------------------------------- process pool
_WORKER: Optional[Worker] = None


def one_thread_per_worker() -> None:
    """Worker processes keep candle's own thread pool to one thread (unless the user set
    RAYON_NUM_THREADS): N workers on N cores would otherwise oversubscribe them. The
    networks' fused kernels run on the calling thread whatever it says; this covers the
    candle ops left outside them. Must run before the first candle op of the process,
    which sizes candle's pool."""
    os.environ.setdefault("RAYON_NUM_THREADS", "1")


def spawned_pool(jobs: int, initializer: Callable[..., None] = one_thread_per_worker,
                 initargs: Tuple[Any, ...] = ()) -> ProcessPoolExecutor:
    """A pool of ``jobs`` freshly spawned worker processes, never forked ones: a fork
    inherits the parent's threads as dead copies (rayon's pool, a Ray or gRPC client, a
    progress bar's monitor), and the child's first parallel op can wait on them forever
    (a CI run hung so in build-reference's doctest). Each worker first runs
    ``initializer`` (by default :func:`one_thread_per_worker`)."""
    return ProcessPoolExecutor(max(1, jobs), mp_context=mp.get_context("spawn"), initializer=initializer, initargs=initargs)


def init_worker(cfg: RunConfig, checkpoints: Optional[str]) -> None:
    """Pool initializer: one Worker (models, envs) per process."""
    global _WORKER
    one_thread_per_worker()
    _WORKER = Worker(cfg, checkpoints)


def run_in_worker(key: EpisodeKey) -> Dict[str, Any]:
    assert _WORKER is not None, "init_worker did not run"
    return _WORKER.run(key)
