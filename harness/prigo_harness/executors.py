"""Where episodes run: in this process, or in a pool of spawned worker processes (one
Worker, hence one set of envs and loaded models, per process). Both yield records as
episodes finish; the caller alone writes them.
"""

from __future__ import annotations

import multiprocessing as mp
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from typing import Any, Dict, Iterator, List, Optional

from .episode import Worker, init_worker, run_in_worker
from .errors import ConfigError
from .runconfig import EpisodeKey

EXECUTORS = ("serial", "process")


def serial(cfg: Dict[str, Any], keys: List[EpisodeKey], checkpoints: Optional[str] = None) -> Iterator[Dict[str, Any]]:
    worker = Worker(cfg, checkpoints)
    try:
        for k in keys:
            yield worker.run(k)
    finally:
        worker.close()


def process_pool(
    cfg: Dict[str, Any], keys: List[EpisodeKey], workers: int, checkpoints: Optional[str] = None
) -> Iterator[Dict[str, Any]]:
    """At most 2 x workers episodes in flight, so an interrupt loses little work."""
    ctx = mp.get_context("spawn")
    with ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=init_worker, initargs=(cfg, checkpoints)) as pool:
        pending = iter(keys)
        running = set()
        try:
            for k in pending:
                running.add(pool.submit(run_in_worker, k))
                if len(running) >= 2 * workers:
                    done, running = wait(running, return_when=FIRST_COMPLETED)
                    for f in done:
                        yield f.result()
            while running:
                done, running = wait(running, return_when=FIRST_COMPLETED)
                for f in done:
                    yield f.result()
        except BaseException:
            pool.shutdown(wait=False, cancel_futures=True)
            raise


def execute(name: str, cfg: Dict[str, Any], keys: List[EpisodeKey], workers: int, checkpoints: Optional[str] = None) -> Iterator[Dict[str, Any]]:
    if name == "serial" or (name == "process" and workers == 1):
        return serial(cfg, keys, checkpoints)
    if name == "process":
        return process_pool(cfg, keys, workers, checkpoints)
    raise ConfigError(f"unknown executor {name!r}; valid: {', '.join(EXECUTORS)}")
