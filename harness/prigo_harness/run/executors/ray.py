"""Episodes on Ray: one actor per worker, each holding one :class:`~prigo_harness.run.worker.Worker`
(its envs and loaded checkpoints), on a local instance or on a multi-node cluster.

The driver dispatches :class:`~prigo_harness.run.config.EpisodeKey` s to the actors, at
most :data:`IN_FLIGHT` per actor, and yields records as they finish; it alone writes
them (``runner.main``), so resume, error isolation and tables are those of the other
executors. A worker process that dies mid-episode (SIGKILL, OOM) costs a retry: Ray
restarts the actor and re-runs its unfinished calls (``max_restarts``,
``max_task_retries``); once an actor is out of restarts its episodes go to the others.
An episode is yielded exactly once, when its call returns, so nothing is lost or
duplicated; and episodes are deterministic in their key, so a retried one records the
same as a first try.

Bad input fails before any episode with a :class:`~prigo_harness.errors.ConfigError`
(``run`` exits 2): an address that is not HOST:PORT, nothing listening there, no Ray
answering within the timeout, a Ray or Python version other than the cluster's, fewer
CPUs than workers, or a worker that cannot build its Worker.

Example (a local instance with 2 actors; ``ray`` must be installed):
    >>> from prigo_harness.run.executors.ray import RayExecutor
    >>> from prigo_harness.run.config import load
    >>> from prigo_harness.run.episodes import episode_keys
    >>> cfg = load("quick", suites=("libero_goal",), tasks=(0,), policies=("fp",), step_budget=8)
    >>> with RayExecutor(None, workers=2) as rx:  # doctest: +SKIP
    ...     rx.start(cfg, checkpoints=None)
    ...     records = list(rx.run(episode_keys(cfg)))
    >>> len(records)                               # doctest: +SKIP
    2

(Skipped under pytest's doctest run: starting Ray takes ~5 s and the Ray tests in
``tests/run/test_ray.py`` run this against a real loopback cluster.)
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import time
from collections import Counter, deque
from typing import Any, Deque, Dict, Iterator, List, Optional, Tuple

from ...errors import ConfigError
from ..config import RunConfig, Runtime
from ..episodes import EpisodeKey
from ..worker import MAX_LOSSES, lost_record

#: Calls queued per actor: one running, one ready to start, so an actor never waits
#: for the driver, and an interrupt or a lost actor costs at most two episodes each.
IN_FLIGHT = 2
#: Restarts of a killed actor process, and re-runs of the calls it had not finished.
MAX_RESTARTS = 3
MAX_TASK_RETRIES = 3
#: An episode whose actor died for good this many times is recorded as an error
#: (it probably kills its worker, e.g. a segfault in the simulator) instead of
#: taking down every actor in turn.
DEFAULT_CONNECT_TIMEOUT_S = Runtime.connect_timeout_s
#: How long the actors may take to import the simulator and load the checkpoints.
READY_TIMEOUT_S = 600.0

# Run in a child interpreter, so a cluster that accepts TCP but never answers as Ray
# (or a node-address mix-up, where ray.init retries for minutes) cannot hang the driver.
_PROBE = r"""
import json, sys
import ray
ray.init(address=sys.argv[1], log_to_driver=False, logging_level="ERROR")
res = ray.cluster_resources()
print("PRIGO_PROBE " + json.dumps({"cpus": res.get("CPU", 0.0), "nodes": sum(1 for n in ray.nodes() if n.get("Alive"))}))
ray.shutdown()
"""


def _ray() -> Any:
    try:
        import ray
    except ImportError:
        raise ConfigError("--executor ray needs Ray: pip install 'prigo-harness[ray]' (or ray==2.61.0)") from None
    return ray


def parse_address(address: str) -> Tuple[str, int]:
    """``"HOST:PORT"`` -> (host, port); anything else is a ConfigError.

    >>> parse_address("10.0.0.5:6379")
    ('10.0.0.5', 6379)
    """
    host, sep, port = address.strip().rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ConfigError(f"--address must be HOST:PORT (the head's `ray start --head --port`), got {address!r}")
    return host.strip("[]"), int(port)


def check_reachable(address: str, timeout_s: float) -> None:
    """A TCP connect to the head's GCS port, so a wrong address fails in seconds."""
    host, port = parse_address(address)
    try:
        with socket.create_connection((host, port), timeout=timeout_s):
            pass
    except OSError as e:
        raise ConfigError(
            f"no Ray cluster reachable at {address} ({e.strerror or e} within {timeout_s:g} s); "
            f"start one with `ray start --head --port {port}` there, or drop --address for a local instance"
        ) from None


def explain_connect_error(address: str, text: str) -> ConfigError:
    """A ConfigError naming what went wrong, from the error text of ``ray.init``.

    >>> str(explain_connect_error("h:1", "RuntimeError: Version mismatch: The cluster was started with:"))[:42]
    'Ray/Python version mismatch with the clust'
    """
    lines = [ln.strip() for ln in text.strip().splitlines() if ln.strip()]
    if "Version mismatch" in text:
        i = next(j for j, ln in enumerate(lines) if "Version mismatch" in ln)
        detail = " ".join(lines[i:i + 6]).replace("RuntimeError: ", "")
        return ConfigError(
            f"Ray/Python version mismatch with the cluster at {address}: {detail}; "
            "install the same Ray (ray==2.61.0, the [ray] extra) and Python on the driver and every node"
        )
    last = next((ln for ln in reversed(lines) if "Error" in ln), lines[-1] if lines else "no output")
    if "authentication" in text.lower() or "auth_token" in text.lower():
        return ConfigError(f"the Ray cluster at {address} refused this driver's token: {last[:400]}")
    return ConfigError(f"cannot connect to Ray at {address}: {last[:400]}")


def probe(address: str, timeout_s: float) -> Dict[str, float]:
    """Connects to the cluster from a child interpreter; returns its CPUs and live nodes."""
    try:
        p = subprocess.run([sys.executable, "-c", _PROBE, address], capture_output=True, text=True, timeout=timeout_s)
    except subprocess.TimeoutExpired:
        raise ConfigError(
            f"{address} accepts connections but no Ray cluster answered within {timeout_s:g} s "
            "(is it the head's GCS port, and does the head advertise an address this machine can reach?)"
        ) from None
    for line in p.stdout.splitlines():
        if line.startswith("PRIGO_PROBE "):
            return json.loads(line[len("PRIGO_PROBE "):])
    raise explain_connect_error(address, p.stderr + p.stdout)


class EpisodeActor:
    """The body of one Ray actor: a Worker built once, then one episode per call."""

    def __init__(self, cfg: RunConfig, checkpoints: Optional[str]) -> None:
        from ..worker import Worker, one_thread_per_worker

        one_thread_per_worker()
        self.worker = Worker(cfg, checkpoints)
        # Load every checkpoint now: a node without them fails at start, with the
        # CheckpointError, instead of turning each of its episodes into an error record.
        for suite in cfg.suites:
            for name in cfg.policies:
                self.worker.policy(suite, name)
                for tax in cfg.taxonomies:
                    self.worker.guidance(name, suite, tax)

    def pid(self) -> int:
        return os.getpid()

    def run(self, key: EpisodeKey) -> Dict[str, Any]:
        return self.worker.run(key)

    def close(self) -> None:
        self.worker.close()


class RayExecutor:
    """A Ray connection plus ``workers`` episode actors; :meth:`close` (or ``with``)
    kills the actors and disconnects (shutting down the instance it started). A
    connection this process already holds (``ray.init`` called before) is used as it
    is, and left open."""

    def __init__(self, address: Optional[str], workers: int, connect_timeout_s: float = DEFAULT_CONNECT_TIMEOUT_S) -> None:
        if workers < 1:
            raise ConfigError(f"--workers must be >= 1, got {workers}")
        if address is not None:
            # Checked before Ray is even imported: a typo costs seconds, not a hang.
            check_reachable(address, connect_timeout_s)
        elif "ray" not in sys.modules:
            # A local instance is one node: keep it on loopback instead of the machine's
            # external address (Ray reads this once, at import).
            os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")
        ray = _ray()
        self.ray = ray
        self.address = address
        self.workers = workers
        self.actors: List[Any] = []
        self.pids: List[int] = []  # the actors' processes, as first started
        self.timings: Dict[str, float] = {}
        t0 = time.perf_counter()
        self.owned = not ray.is_initialized()
        if address is not None:
            info = probe(address, connect_timeout_s)
            if info["cpus"] < workers:
                raise ConfigError(
                    f"the Ray cluster at {address} has {info['cpus']:g} CPUs on {info['nodes']} node(s); "
                    f"--workers {workers} needs one CPU per worker (lower --workers or add nodes)"
                )
        if self.owned:
            try:
                if address is None:
                    ray.init(address="local", num_cpus=workers, include_dashboard=False, logging_level="WARNING")
                else:
                    ray.init(address=address, logging_level="WARNING")
            except Exception as e:  # Ray raises RuntimeError, ConnectionError, its own types
                raise explain_connect_error(address or "a local instance", f"{type(e).__name__}: {e}") from None
        self.timings["connect_s"] = time.perf_counter() - t0

    def start(self, cfg: RunConfig, checkpoints: Optional[str]) -> None:
        """Creates the actors and waits until each has built its Worker."""
        ray = self.ray
        t0 = time.perf_counter()
        remote = ray.remote(EpisodeActor).options(
            num_cpus=1,  # one actor per core, spread over the nodes
            max_restarts=MAX_RESTARTS,
            max_task_retries=MAX_TASK_RETRIES,
            scheduling_strategy="SPREAD",
        )
        self.actors = [remote.remote(cfg, checkpoints) for _ in range(self.workers)]
        try:
            self.pids = ray.get([a.pid.remote() for a in self.actors], timeout=READY_TIMEOUT_S)
        except ray.exceptions.GetTimeoutError:
            self.close()
            raise ConfigError(f"the Ray workers did not start within {READY_TIMEOUT_S:g} s") from None
        except ray.exceptions.RayError as e:
            self.close()
            raise ConfigError(f"a Ray worker could not build its envs and models: {str(e)[-1500:]}") from None
        self.timings["start_s"] = time.perf_counter() - t0

    def run(self, keys: List[EpisodeKey]) -> Iterator[Dict[str, Any]]:
        """Yields one record per key, in completion order."""
        ray = self.ray
        if not self.actors:
            raise RuntimeError("RayExecutor.start was not called")
        queue: Deque[EpisodeKey] = deque(keys)
        inflight: Dict[Any, Tuple[int, EpisodeKey]] = {}
        load = [0] * len(self.actors)
        alive = set(range(len(self.actors)))
        resting: Dict[int, float] = {}  # actor -> until when it gets no work (unreachable)
        losses: Counter = Counter()  # actor deaths under an episode
        asks: Counter = Counter()  # every time an episode came back without a record

        def fill() -> None:
            now = time.monotonic()
            ready = [j for j in alive if resting.get(j, 0.0) <= now]
            while queue and ready:
                # Least-loaded first, so a restarted actor picks work up again at once.
                i = min(ready, key=lambda j: load[j])
                if load[i] >= IN_FLIGHT:
                    return
                key = queue.popleft()
                inflight[self.actors[i].run.remote(key)] = (i, key)
                load[i] += 1

        try:
            while inflight or (queue and alive):
                fill()
                if not inflight:  # every live actor is resting: wait for one
                    time.sleep(0.2)
                    continue
                # A timeout, so resting actors get work again without a result arriving.
                done, _ = ray.wait(list(inflight), num_returns=1, timeout=1.0)
                for ref in done:
                    i, key = inflight.pop(ref)
                    load[i] -= 1
                    try:
                        rec = ray.get(ref)
                    except ray.exceptions.RayActorError as e:
                        asks[key] += 1
                        if isinstance(e, ray.exceptions.ActorDiedError):
                            # Out of restarts: this actor is gone; its episodes go elsewhere.
                            alive.discard(i)
                            losses[key] += 1
                        else:
                            # Unreachable for now (its death not yet known, or restarting):
                            # give the episode to another actor, and this one a rest.
                            resting[i] = time.monotonic() + 2.0
                        if losses[key] >= MAX_LOSSES or asks[key] > 5 * MAX_LOSSES:
                            yield lost_record(key, str(e))
                        else:
                            queue.appendleft(key)
                        continue
                    yield rec
            if queue:
                raise RuntimeError(f"every Ray worker died; {len(queue)} episodes were not run (rerun with --resume)")
        finally:
            for ref in inflight:  # an interrupt or an early break: drop what is queued
                try:
                    ray.cancel(ref, force=False)
                except Exception:  # already finished, or its actor is gone
                    pass

    def close(self) -> None:
        ray = self.ray
        if self.actors:
            try:
                ray.get([a.close.remote() for a in self.actors], timeout=30)
            except Exception:  # a dead or wedged actor: killed below anyway
                pass
            for a in self.actors:
                ray.kill(a, no_restart=True)
            self.actors = []
        if self.owned and ray.is_initialized():
            ray.shutdown()

    def __enter__(self) -> "RayExecutor":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


def ray_pool(
    cfg: RunConfig, keys: List[EpisodeKey], workers: int, checkpoints: Optional[str] = None,
    address: Optional[str] = None, connect_timeout_s: float = DEFAULT_CONNECT_TIMEOUT_S,
) -> Iterator[Dict[str, Any]]:
    """Connect, start, run, close: the one-call form behind ``executors.execute``."""
    with RayExecutor(address, workers, connect_timeout_s) as rx:
        rx.start(cfg, checkpoints)
        yield from rx.run(keys)
