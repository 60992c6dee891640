"""Where episodes run: in this process, in a pool of spawned worker processes (one
Worker, hence one set of envs and loaded models, per process), or on Ray actors (one
Worker per actor, local or on a cluster: :mod:`prigo_harness.run.executors.ray`). All
yield records as episodes finish; the caller alone writes them.

Ray is optional (the ``[ray]`` extra) and imported only when ``ray`` is asked for.
:func:`connect` opens the Ray side before a run writes anything, so a bad ``--address``
fails up front; :func:`execute` runs on it (or connects by itself when given none).

Example:
    >>> from prigo_harness.run.config import Runtime
    >>> from prigo_harness.run.executors import connect
    >>> connect(Runtime(workers=2)) is None      # nothing to open for a pool
    True
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Dict, Iterator, List, Optional

from ..config import RunConfig, Runtime
from ..episodes import EpisodeKey
from ..worker import Worker
from .pool import WorkerPool, process_pool

if TYPE_CHECKING:
    from .ray import RayExecutor


def serial(cfg: RunConfig, keys: List[EpisodeKey], checkpoints: Optional[str] = None) -> Iterator[Dict[str, Any]]:
    worker = Worker(cfg, checkpoints)
    try:
        for k in keys:
            yield worker.run(k)
    finally:
        worker.close()


def connect(rt: Runtime, cfg: Optional[RunConfig] = None) -> Optional["RayExecutor"]:
    """For ``ray``: connects (or starts a local instance) and, given `cfg`, starts the
    actors; a ConfigError on bad input. None for the other executors."""
    if rt.executor != "ray":
        return None
    from .ray import RayExecutor  # Ray only when asked for

    rx = RayExecutor(rt.address, rt.workers, rt.connect_timeout_s)
    if cfg is not None:
        try:
            rx.start(cfg, rt.checkpoints)
        except BaseException:
            rx.close()
            raise
    return rx


def execute(rt: Runtime, cfg: RunConfig, keys: List[EpisodeKey], session: Optional[Any] = None) -> Iterator[Dict[str, Any]]:
    """Records of `keys`, as they finish. For ``ray``, `session` is a started
    :func:`connect` (left open); without one a local instance is started and shut down.
    For ``process``, `session` may be a :class:`~.pool.WorkerPool` the caller keeps open."""
    if rt.executor == "serial" or (rt.executor == "process" and rt.workers == 1):
        return serial(cfg, keys, rt.checkpoints)
    if rt.executor == "process":
        if isinstance(session, WorkerPool):  # kept across runs by the caller (calibrate)
            return session.run(keys, cfg)
        return process_pool(cfg, keys, rt.workers, rt.checkpoints)
    if session is not None:
        return session.run(keys)
    from .ray import ray_pool

    return ray_pool(cfg, keys, rt.workers, rt.checkpoints, rt.address, rt.connect_timeout_s)
