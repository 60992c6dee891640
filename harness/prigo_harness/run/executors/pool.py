"""Episodes in spawned worker processes that heal: a worker that dies (the OOM killer, a
segfault in a native library, an abort, ``kill -9``) costs a retry of the one episode it
was running, never the run.

Each worker process holds one :class:`~prigo_harness.run.worker.Worker` (its envs and
loaded models) and runs one episode at a time, sent over its own pipe, so the parent
always knows which episode a dead worker had: that episode is queued again (its retry
counter raised) on a fresh worker, and the others go on. An episode that has killed
:data:`~prigo_harness.run.worker.MAX_LOSSES` workers is a poison episode: it becomes an
error record naming the exit code or signal and the last lines that worker wrote, and
the run continues. Records are those of an uninterrupted run for every other episode
(each episode is a pure function of its key).

A worker's stderr goes to its own log file (``workers/worker-<slot>.log`` beside the
run's ``run.log``, else a temporary folder), with :mod:`faulthandler` on, so a native
crash leaves its Python traceback there; SIGINT is the parent's to handle.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
import tempfile
from collections import deque
from dataclasses import dataclass, field
from multiprocessing.connection import Connection, wait
from pathlib import Path
from typing import Any, Callable, Deque, Dict, Iterator, List, Optional

from ... import console
from ...errors import SimulationError
from ..config import RunConfig
from ..episodes import EpisodeKey
from ..worker import MAX_LOSSES, Worker, lost_record, one_thread_per_worker

#: How many workers may die in a run before it stops (a machine that kills everything
#: must not loop forever); per worker slot it is MAX_LOSSES per episode anyway.
MAX_DEATHS_PER_WORKER = 10
#: A worker that dies before it is ready (while importing or loading the models) has no
#: episode to blame: after this many such deaths in a row the run stops and says why.
MAX_START_FAILURES = 3
READY = "ready"
TAIL_LINES = 20


def _serve(conn: Connection, cfg: RunConfig, checkpoints: Optional[str], log: str,
           hook: Optional[Callable[[Worker], None]]) -> None:
    """A worker process: build the Worker, then answer one key with one record until None."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    fd = os.open(log, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
    os.dup2(fd, 2)
    import faulthandler
    import sys

    sys.stderr = os.fdopen(2, "w", buffering=1, closefd=False)
    faulthandler.enable()
    one_thread_per_worker()
    worker = Worker(cfg, checkpoints)
    if hook is not None:
        hook(worker)
    conn.send(READY)  # only now does the parent hand this worker an episode
    try:
        while True:
            key = conn.recv()
            if key is None:
                return
            if isinstance(key, RunConfig):  # the next run's config (WorkerPool.run): a fresh Worker
                worker.close()
                worker = Worker(key, checkpoints)
                if hook is not None:
                    hook(worker)
                conn.send(READY)
                continue
            conn.send(worker.run(key))
    except (EOFError, BrokenPipeError):  # the parent is gone
        return
    finally:
        worker.close()


@dataclass
class _Slot:
    index: int
    proc: Any
    conn: Connection
    log: Path
    cfg: Any = None
    """The config this worker was built from (or has been sent)."""
    key: Optional[EpisodeKey] = None
    deaths: int = 0
    ready: bool = False
    start_failures: int = 0


@dataclass
class _Pool:
    cfg: RunConfig
    checkpoints: Optional[str]
    hook: Optional[Callable[[Worker], None]]
    logs: Path
    slots: List[_Slot] = field(default_factory=list)
    ctx: Any = field(default_factory=lambda: mp.get_context("spawn"))

    def start(self, index: int, deaths: int = 0, start_failures: int = 0) -> _Slot:
        parent, child = self.ctx.Pipe()
        log = self.logs / f"worker-{index}.log"
        proc = self.ctx.Process(target=_serve, args=(child, self.cfg, self.checkpoints, str(log), self.hook), daemon=True)
        proc.start()
        child.close()
        return _Slot(index, proc, parent, log, cfg=self.cfg, deaths=deaths, start_failures=start_failures)

    def close(self) -> None:
        for s in self.slots:
            try:
                s.conn.send(None)
            except (OSError, ValueError):
                pass
        for s in self.slots:
            s.proc.join(timeout=5)
            if s.proc.is_alive():
                s.proc.kill()
                s.proc.join()


def _cause(slot: _Slot) -> str:
    code = slot.proc.exitcode
    if code is not None and code < 0:
        try:
            name = signal.Signals(-code).name
        except ValueError:
            name = f"signal {-code}"
        return f"killed by {name}"
    return f"exited with code {code}"


def _tail(path: Path, n: int = TAIL_LINES) -> str:
    try:
        return "\n".join(path.read_text(errors="replace").splitlines()[-n:])
    except OSError:
        return ""


def _log_dir() -> Path:
    run_log = os.environ.get(console.LOG_ENV)
    d = Path(run_log).parent / "workers" if run_log else Path(tempfile.mkdtemp(prefix="prigo-workers-"))
    d.mkdir(parents=True, exist_ok=True)
    return d


def process_pool(
    cfg: RunConfig, keys: List[EpisodeKey], workers: int, checkpoints: Optional[str] = None,
    hook: Optional[Callable[[Worker], None]] = None,
) -> Iterator[Dict[str, Any]]:
    """Records of ``keys`` as they finish, from ``workers`` healing worker processes.

    ``hook`` (a picklable module-level function) runs in each worker on its fresh
    Worker: tests use it to inject faults. Raises SimulationError when workers keep dying
    (:data:`MAX_DEATHS_PER_WORKER` per slot), or die :data:`MAX_START_FAILURES` times in a
    row before they are ready (a broken install: no episode is to blame)."""
    pool = WorkerPool(workers, checkpoints, hook)
    try:
        yield from pool.run(keys, cfg)
    finally:
        pool.close()


class WorkerPool:
    """The healing worker processes of :func:`process_pool`, kept across runs: each
    :meth:`run` may bring another config, which the live workers rebuild their Worker
    from (models, guidance and envs anew; the processes, their imports and their logs
    stay), so many short runs (``calibrate``'s) do not each pay a pool's start-up."""

    def __init__(self, workers: int, checkpoints: Optional[str] = None, hook: Optional[Callable[[Worker], None]] = None) -> None:
        self.workers, self.checkpoints, self.hook = workers, checkpoints, hook
        self.pool: Optional[_Pool] = None

    def run(self, keys: List[EpisodeKey], cfg: RunConfig) -> Iterator[Dict[str, Any]]:
        """Records of ``keys`` under ``cfg``, as they finish (see :func:`process_pool`)."""
        if self.pool is not None and any(s.key is not None for s in self.pool.slots):
            self.close()  # an abandoned run's episodes are still out: their answers must not land here
        if self.pool is None:
            self.pool = _Pool(cfg, self.checkpoints, self.hook, _log_dir())
        pool = self.pool
        pool.cfg = cfg
        for s in pool.slots:
            if s.cfg != cfg:  # a fresh Worker of the new config; no episode until it is ready
                s.cfg, s.ready = cfg, False
                try:
                    s.conn.send(cfg)
                except (BrokenPipeError, OSError):
                    pass  # a dead worker: its sentinel fires and it is restarted
        while len(pool.slots) < (min(self.workers, len(keys)) or 1):
            pool.slots.append(pool.start(len(pool.slots)))
        queue: Deque[EpisodeKey] = deque(keys)
        losses: Dict[EpisodeKey, int] = {}
        remaining = len(keys)
        for s in pool.slots:
            if s.ready:
                _feed(s, queue)
        while remaining:
            ready = wait([s.conn for s in pool.slots] + [s.proc.sentinel for s in pool.slots])
            for s in list(pool.slots):
                if s.conn in ready and s.proc.is_alive() or s.conn.poll():
                    try:
                        msg = s.conn.recv()
                    except (EOFError, OSError):
                        msg = None  # it died while answering: handled below as a death
                    if msg == READY:
                        s.ready, s.start_failures = True, 0
                        _feed(s, queue)
                        continue
                    if msg is not None and s.key is not None:
                        s.key = None
                        remaining -= 1
                        yield msg
                        _feed(s, queue)
                        continue
                if s.proc.sentinel in ready or (s.conn in ready and not s.proc.is_alive()):
                    s.proc.join()
                    if not s.ready:
                        if s.start_failures + 1 >= MAX_START_FAILURES:
                            raise SimulationError(
                                f"worker {s.index} died {s.start_failures + 1} times before it was ready ({_cause(s)}); "
                                f"its last lines ({s.log}):\n{_tail(s.log)}")
                        pool.slots[pool.slots.index(s)] = pool.start(s.index, s.deaths, s.start_failures + 1)
                        continue
                    lost = s.key
                    if lost is not None:
                        losses[lost] = losses.get(lost, 0) + 1
                        if losses[lost] >= MAX_LOSSES:
                            remaining -= 1
                            yield lost_record(lost, f"{_cause(s)}; the worker's last lines ({s.log}):\n{_tail(s.log)}")
                        else:
                            queue.appendleft(lost)  # first in line again, on a fresh worker
                    if s.deaths + 1 > MAX_DEATHS_PER_WORKER:
                        raise SimulationError(f"worker {s.index} died {s.deaths + 1} times ({_cause(s)}); last lines:\n{_tail(s.log)}")
                    pool.slots[pool.slots.index(s)] = pool.start(s.index, s.deaths + 1)

    def close(self) -> None:
        if self.pool is not None:
            self.pool.close()
            self.pool = None


def _feed(slot: _Slot, queue: Deque[EpisodeKey]) -> None:
    if queue and slot.key is None:
        slot.key = queue.popleft()
        try:
            slot.conn.send(slot.key)
        except (BrokenPipeError, OSError):
            pass  # a dead worker: its sentinel fires and the key is retried
