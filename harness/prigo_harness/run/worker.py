"""One episode (or one chain) of one arm, run inside a worker process.

A :class:`Worker` loads each checkpoint once and keeps one env per (suite, task);
:meth:`Worker.run` turns an :class:`~prigo_harness.run.config.EpisodeKey` into a record.
An exception inside an episode becomes an error record with its traceback.
"""

from __future__ import annotations

import os
import time
import traceback
from typing import Any, Dict, Optional, Tuple

import gymnasium as gym
import numpy as np

from .. import core
from ..training.demos import DEFAULT_THRESHOLDS
from ..envs import CHAIN_SUITE, env_id
from ..policies.native import NativeChunkPolicy, NativePredictor, check_compatible
from .config import EpisodeKey
from ..policies.wrapper import PrimitiveGuidanceWrapper


def guidance_for(cfg: Dict[str, Any], taxonomy: str, thresholds: Optional[Tuple[float, float, float]]) -> core.Guidance:
    g = dict(cfg["guidance"])
    if "window" in g:
        g["window"] = tuple(g["window"])
    if g.get("scores") == "calibrated":
        g["thresholds"] = thresholds
    return core.Guidance(taxonomy=taxonomy, **g)


class Worker:
    """Per-process state: loaded models and open envs."""

    def __init__(self, cfg: Dict[str, Any], checkpoints: Optional[str] = None) -> None:
        from ..policies import checkpoints  # the native extension; loaded in the worker, not at import

        self.cfg = cfg
        self.models = checkpoints
        self.root = checkpoints
        self._policies: Dict[Tuple[str, str], NativeChunkPolicy] = {}
        self._panets: Dict[Tuple[str, str], NativePredictor] = {}
        self._envs: Dict[Tuple[str, int], gym.Env] = {}

    def policy(self, suite: str, name: str) -> NativeChunkPolicy:
        if (suite, name) not in self._policies:
            self._policies[(suite, name)] = NativeChunkPolicy(self.models.load_policy(suite, name, root=self.root))
        return self._policies[(suite, name)]

    def panet(self, suite: str, taxonomy: str) -> NativePredictor:
        if (suite, taxonomy) not in self._panets:
            self._panets[(suite, taxonomy)] = NativePredictor(self.models.load_panet(suite, taxonomy, root=self.root))
        return self._panets[(suite, taxonomy)]

    def env(self, key: EpisodeKey) -> Tuple[gym.Env, bool]:
        """The episode's env, and whether the caller owns (and closes) it."""
        kwargs: Dict[str, Any] = {"step_budget": self.cfg["step_budget"]} if self.cfg.get("step_budget") else {}
        kwargs["stepping"] = self.cfg["stepping"]
        if key.suite == CHAIN_SUITE:
            # A chain env is bound to its chain; chains are not revisited, so no cache.
            return gym.make(env_id(CHAIN_SUITE), chain=key.chain, **kwargs), True
        if (key.suite, key.task) not in self._envs:
            self._envs[(key.suite, key.task)] = gym.make(env_id(key.suite), task=key.task, **kwargs)
        return self._envs[(key.suite, key.task)], False

    def run(self, key: EpisodeKey) -> Dict[str, Any]:
        t0 = time.perf_counter()
        try:
            rec = self._episode(key)
        except Exception as e:  # recorded, and the run goes on
            rec = {"error": {"type": type(e).__name__, "message": str(e), "traceback": traceback.format_exc()}}
        rec.update(key.as_dict())
        rec["wall_s"] = round(time.perf_counter() - t0, 3)
        return rec

    def _episode(self, key: EpisodeKey) -> Dict[str, Any]:
        policy = self.policy(key.suite, key.policy)
        guided = key.arm == "pg"
        panet = self.panet(key.suite, key.taxonomy) if guided else None
        thresholds = tuple(panet.model.thresholds) if panet else tuple(DEFAULT_THRESHOLDS.values())
        guidance = guidance_for(self.cfg, key.taxonomy, thresholds) if guided else None
        if guided:
            check_compatible(policy, panet, guidance)
        env, owned = self.env(key)
        try:
            return self._rollout(key, env, policy, panet, guidance, thresholds)
        finally:
            if owned:
                env.close()

    def _rollout(self, key, env, policy, panet, guidance, thresholds) -> Dict[str, Any]:
        guided = guidance is not None
        w = PrimitiveGuidanceWrapper(env, policy, panet, guidance, self.cfg["n_action_steps"], thresholds=thresholds)
        w.reset(seed=key.env_seed, options={"init_state": key.init_state})
        hist = np.zeros(8, dtype=np.int64)
        conf = np.zeros((8, 8), dtype=np.int64)
        ms, before, after = [], [], []
        timeline: Dict[str, list] = {"labels": [], "panet": []}
        steps = 0
        while True:
            _, _, terminated, truncated, info = w.step(None)
            labels = info["labels"]
            steps += len(labels)
            ms.append(info["sample_ms"])
            hist += np.bincount(labels, minlength=8)
            timeline["labels"] += labels.tolist()
            if guided and key.taxonomy == "full":
                p = info["panet"]
                pred = np.argmax(p, axis=-1) if p.ndim == 2 else np.full(len(labels), np.argmax(p))
                np.add.at(conf, (labels, pred[: len(labels)]), 1)
                timeline["panet"] += pred[: len(labels)].tolist()
            g = info["guidance"]
            if "loss_before" in g:
                before.append(float(np.mean(g["loss_before"])))
            if "loss_after" in g:
                after.append(float(np.mean(g["loss_after"])))
            if terminated or truncated:
                break
        rec: Dict[str, Any] = {
            "steps": steps,
            "chunks": len(ms),
            "sample_ms": float(np.mean(ms)),
            "label_hist": hist.tolist(),
            "timeline": timeline,
        }
        if key.suite == CHAIN_SUITE:
            rec["completed"] = int(info["subtasks_done"])
        else:
            rec["success"] = bool(info["is_success"])
        if guided and key.taxonomy == "full":
            rec["confusion"] = conf.tolist()
        if before:
            rec["loss_before"] = float(np.mean(before))
        if after:
            rec["loss_after"] = float(np.mean(after))
        return rec

    def close(self) -> None:
        for e in self._envs.values():
            e.close()


# --------------------------------------------------------------- process pool
_WORKER: Optional[Worker] = None


def one_thread_per_worker() -> None:
    """Worker processes run the native networks on one thread each (unless the user set
    RAYON_NUM_THREADS): N workers on N cores would otherwise oversubscribe them, and the
    small networks run about 2x faster single-threaded here. Must run before the first
    candle op of the process, which sizes rayon's pool."""
    os.environ.setdefault("RAYON_NUM_THREADS", "1")


def init_worker(cfg: Dict[str, Any], checkpoints: Optional[str]) -> None:
    """Pool initializer: one Worker (models, envs) per process."""
    global _WORKER
    one_thread_per_worker()
    _WORKER = Worker(cfg, checkpoints)


def run_in_worker(key: EpisodeKey) -> Dict[str, Any]:
    assert _WORKER is not None, "init_worker did not run"
    return _WORKER.run(key)
