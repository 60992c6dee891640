"""Episodes in a pool of spawned worker processes, each holding one
:class:`~prigo_harness.run.worker.Worker` (its envs and loaded models)."""

from __future__ import annotations

import multiprocessing as mp
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from typing import Any, Dict, Iterator, List, Optional

from ..config import RunConfig
from ..episodes import EpisodeKey
from ..worker import init_worker, run_in_worker


def process_pool(cfg: RunConfig, keys: List[EpisodeKey], workers: int, checkpoints: Optional[str] = None) -> Iterator[Dict[str, Any]]:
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
