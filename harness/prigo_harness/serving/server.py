"""The policy server: one :class:`ServedPolicy` behind a WebSocket, one session (its own
observation history) per connection.

Each chunk request runs the whole sampling loop here, through the Rust core's sampler
(:class:`~prigo_harness.policies.protocols.SamplingPolicyAdapter`), guided or not: no
denoising step crosses the socket. Requests are served one at a time (a lock around
the model), so timings and results do not depend on how many clients are connected.

Trust boundary: it binds to 127.0.0.1 unless told otherwise, and any other address
needs a token (``PRIGO_SERVER_TOKEN``), checked in constant time during the handshake
(a wrong one gets HTTP 401). Messages are msgpack with raw array buffers
(:mod:`.protocol`), never pickle; a message over the limit, malformed, or with a wrong
field, shape or dtype gets an error reply and the connection (and the server) goes on.
A frame over twice the limit is refused by the WebSocket layer itself (close code 1009).
"""

from __future__ import annotations

import hmac
import ipaddress
import sys
import threading
import time
import traceback
from http import HTTPStatus
from typing import Any, Dict, Mapping, Optional, Protocol, Tuple

import numpy as np

from .. import _core
from ..errors import ConfigError, PriGoError, ProtocolError
from ..policies.protocols import SamplingPolicy, SamplingPolicyAdapter
from . import protocol
from .observation import IMAGES
from .protocol import array, checked_array, checked_image, field

TOKEN_ENV = "PRIGO_SERVER_TOKEN"
#: A chunk request may carry at most this many observations (the client sends only the
#: last n_obs_steps ones; this bounds the work a request can ask for).
MAX_OBSERVED = 64


class ServedPolicy(SamplingPolicy, Protocol):
    """A :class:`~prigo_harness.policies.protocols.SamplingPolicy` that can be served:
    ``observation_spec`` names the features it reads (``{name: shape}``),
    ``n_obs_steps`` its history length, ``identity()`` what the run's manifest records
    (checkpoint hash, library versions) and ``fork()`` a twin with its own history."""

    observation_spec: Mapping[str, Tuple[int, ...]]
    n_obs_steps: int

    def identity(self) -> Dict[str, Any]: ...

    def fork(self) -> "ServedPolicy": ...


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


class Session:
    """One connection's episode state over the shared weights."""

    def __init__(self, served: ServedPolicy, lock: threading.Lock) -> None:
        self.policy = served.fork()
        self.adapter = SamplingPolicyAdapter(self.policy)
        self.spec = {k: tuple(v) for k, v in served.observation_spec.items()}
        self.lock = lock
        self.started = False

    def hello(self) -> Dict[str, Any]:
        p = self.policy
        return {
            "type": "hello", "protocol": protocol.PROTOCOL_VERSION, "identity": p.identity(),
            "kind": p.kind, "horizon": int(p.horizon), "action_dim": int(p.action_dim),
            "first_action": self.adapter.first_action, "n_obs_steps": int(p.n_obs_steps),
            "observation": {k: list(v) for k, v in self.spec.items()},
            "sampler": {"kind": p.schedule.kind, "steps": p.schedule.n_steps},
        }

    def obs(self, v: Any, name: str) -> Dict[str, np.ndarray]:
        if not isinstance(v, dict) or set(v) != set(self.spec):
            got = sorted(v) if isinstance(v, dict) else type(v).__name__
            raise ProtocolError(f"{name} must map exactly {sorted(self.spec)} to arrays, got {got}")
        return {k: checked_image(v[k], f"{name}[{k}]", self.spec[k]) if k in IMAGES
                else checked_array(v[k], f"{name}[{k}]", [self.spec[k]]).astype(np.float32) for k in self.spec}

    def handle(self, msg: Dict[str, Any]) -> Dict[str, Any]:
        kind = msg["type"]
        if kind == "hello":
            return self.hello()
        if kind == "reset":
            obs = self.obs(msg.get("obs"), "obs")
            with self.lock:
                self.adapter.reset(obs)
            self.started = True
            return {"type": "ok"}
        if kind == "chunk":
            return self.chunk(msg)
        raise ProtocolError(f"unknown message type {kind!r}; valid: hello, reset, chunk")

    def chunk(self, msg: Dict[str, Any]) -> Dict[str, Any]:
        if not self.started:
            raise ProtocolError("send reset before the first chunk of an episode")
        observed = field(msg, "observed", list)
        if len(observed) > MAX_OBSERVED:
            raise ProtocolError(f"'observed' holds {len(observed)} observations, at most {MAX_OBSERVED} are accepted")
        observed = [self.obs(o, f"observed[{i}]") for i, o in enumerate(observed)]
        obs = self.obs(msg.get("obs"), "obs")
        instruction = field(msg, "instruction", str)
        h, a = self.adapter.horizon, self.adapter.action_dim
        noise = array(msg, "noise", [(h, a)])
        seed = field(msg, "seed", int)
        if not 0 <= seed < 2**64:
            raise ProtocolError(f"'seed' must be in 0..2**64-1, got {seed}")
        state = field(msg, "guidance", str, optional=True)
        guidance = None if state is None else _core.Guidance._from_json(state)
        target = None
        if guidance is not None:
            c = guidance.n_classes
            target = array(msg, "target", [(h, c), (c,)])
        prev_width = field(msg, "prev_width", float)
        if not np.isfinite(prev_width):
            raise ProtocolError("'prev_width' must be finite")
        with self.lock:
            t0 = time.perf_counter()
            for o in observed:
                self.adapter.observe(o)
            chunk, stats = self.adapter.sample_chunk(obs, instruction, noise, seed, guidance=guidance, target=target,
                                                     prev_width=prev_width)
            ms = (time.perf_counter() - t0) * 1e3
        return {"type": "chunk", "chunk": np.asarray(chunk, dtype=np.float64),
                "stats": {k: np.asarray(v, dtype=np.float64) for k, v in stats.items()}, "server_ms": ms}


class PolicyServer:
    """Serves ``served`` on ``host:port`` (port 0: any free port, see :attr:`port`)."""

    def __init__(self, served: ServedPolicy, host: str = "127.0.0.1", port: int = 8765, token: Optional[str] = None,
                 max_message_bytes: int = protocol.MAX_MESSAGE_BYTES, log: Any = sys.stderr) -> None:
        if not is_loopback(host) and not token:
            raise ConfigError(f"binding to {host} (not loopback) needs a token: set {TOKEN_ENV}")
        if max_message_bytes < 1024:
            raise ConfigError(f"max_message_bytes must be at least 1024, got {max_message_bytes}")
        from websockets.sync.server import serve

        self.served, self.token, self.max_bytes, self.log = served, token, max_message_bytes, log
        self.lock = threading.Lock()
        Session(served, self.lock)  # fail here, not at the first connection, if it cannot fork
        self._server = serve(self._handler, host, port, compression=None, max_size=2 * max_message_bytes,
                             process_request=self._authorize, ping_interval=None, server_header=None)
        self.host, self.port = host, int(self._server.socket.getsockname()[1])

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}"

    def _authorize(self, connection: Any, request: Any) -> Any:
        if self.token is None:
            return None
        got = request.headers.get("Authorization", "")
        if hmac.compare_digest(got.encode(), f"Bearer {self.token}".encode()):
            return None
        return connection.respond(HTTPStatus.UNAUTHORIZED, "a valid token is required (Authorization: Bearer ...)\n")

    def _handler(self, ws: Any) -> None:
        from websockets.exceptions import ConnectionClosed

        try:
            self._serve_session(ws)
        except ConnectionClosed:  # the client left, or sent a frame over the WebSocket limit
            pass

    def _serve_session(self, ws: Any) -> None:
        session = Session(self.served, self.lock)
        for frame in ws:
            try:
                reply = session.handle(protocol.decode(frame, self.max_bytes))
                wire = protocol.encode(reply)
            except PriGoError as e:
                wire = protocol.encode(protocol.error_reply(e))
            except Exception as e:  # a bug or a policy failure: answered, logged, never fatal
                print(f"policy server: request failed:\n{traceback.format_exc()}", file=self.log, flush=True)
                wire = protocol.encode({"type": "error", "error": "InternalError", "message": f"{type(e).__name__}: {e}"})
            ws.send(wire)

    def serve_forever(self) -> None:
        self._server.serve_forever()

    def start(self) -> "PolicyServer":
        """Serves from a background thread (tests, benchmarks); :meth:`close` stops it."""
        threading.Thread(target=self.serve_forever, daemon=True).start()
        return self

    def close(self) -> None:
        self._server.shutdown()
