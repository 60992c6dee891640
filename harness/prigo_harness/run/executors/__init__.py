"""Where episodes run: in this process, in a pool of spawned worker processes (one
Worker, hence one set of envs and loaded models, per process), or on Ray actors (one
Worker per actor, local or on a cluster: :mod:`prigo_harness.run.executors.ray`). All yield
records as episodes finish; the caller alone writes them.

Ray is optional (the ``[ray]`` extra) and imported only when ``ray`` is asked for.
:func:`connect` opens the Ray side before a run writes anything, so a bad ``--address``
fails up front; :func:`execute` runs on it (or connects by itself when given none).

Example:
    >>> from prigo_harness.run.executors import connect
    >>> connect("process", workers=2) is None      # nothing to open for a pool
    True
"""

from __future__ import annotations

import multiprocessing as mp
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from typing import TYPE_CHECKING, Any, Dict, Iterator, List, Optional

from ..worker import Worker, init_worker, run_in_worker
from ...errors import ConfigError
from ..config import EpisodeKey

if TYPE_CHECKING:
    from .ray import RayExecutor

EXECUTORS = ("serial", "process", "ray")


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


def connect(
    name: str, workers: int, cfg: Optional[Dict[str, Any]] = None, checkpoints: Optional[str] = None,
    address: Optional[str] = None, connect_timeout_s: Optional[float] = None,
) -> Optional["RayExecutor"]:
    """For ``ray``: connects (or starts a local instance) and, given `cfg`, starts the
    actors; a ConfigError on bad input. None for the other executors."""
    if name not in EXECUTORS:
        raise ConfigError(f"unknown executor {name!r}; valid: {', '.join(EXECUTORS)}")
    if name != "ray":
        if address is not None:
            raise ConfigError("--address is the Ray cluster's; it needs --executor ray")
        return None
    from .ray import DEFAULT_CONNECT_TIMEOUT_S, RayExecutor  # Ray only when asked for

    rx = RayExecutor(address, workers, DEFAULT_CONNECT_TIMEOUT_S if connect_timeout_s is None else connect_timeout_s)
    if cfg is not None:
        try:
            rx.start(cfg, checkpoints)
        except BaseException:
            rx.close()
            raise
    return rx


def execute(
    name: str, cfg: Dict[str, Any], keys: List[EpisodeKey], workers: int, checkpoints: Optional[str] = None,
    session: Optional["RayExecutor"] = None,
) -> Iterator[Dict[str, Any]]:
    """Records of `keys`, as they finish. For ``ray``, `session` is a started
    :func:`connect` (left open); without one a local instance is started and shut down."""
    if name == "serial" or (name == "process" and workers == 1):
        return serial(cfg, keys, checkpoints)
    if name == "process":
        return process_pool(cfg, keys, workers, checkpoints)
    if name == "ray":
        if session is not None:
            return session.run(keys)
        from .ray import ray_pool

        return ray_pool(cfg, keys, workers, checkpoints)
    raise ConfigError(f"unknown executor {name!r}; valid: {', '.join(EXECUTORS)}")
