"""The harness side of a policy server: :class:`RemotePolicy`, a
:class:`~prigo_harness.policies.protocols.ChunkPolicy` whose chunks a server samples.

It pairs arms exactly as a native policy does: the wrapper's initial noise and seed go
over the wire as they are and the server runs the core's sampler on them, so a PG
episode and its no-PG twin share every chunk's noise. Each instance holds its own
connection, and so its own server-side session (observation history); ``fork()`` opens
another one for the other arm. The observations executed between two chunks travel
with the next chunk request (one round trip per chunk, none per env step).

A server that is unreachable, dies, closes the connection or does not answer within
``timeout_s`` raises :class:`~prigo_harness.errors.ServerError` naming the cause; in a
run that is the episode's error record, and ``--resume`` runs it again. The next
``reset`` reconnects. An error reply raises the server's error class (ShapeError,
ProtocolError, ...) with the server's message.
"""

from __future__ import annotations

import os
from collections import deque
from typing import Any, Deque, Dict, Optional

import numpy as np

from .. import errors
from ..errors import ConfigError, ServerError
from . import protocol
from .observation import check_spec, features
from .server import TOKEN_ENV

#: Seconds a chunk may take on the server before the episode fails (DDPM-100 of a large
#: U-Net on a busy CPU stays well below).
DEFAULT_TIMEOUT_S = 120.0


class RemotePolicy:
    """A chunk policy served at ``url`` (``ws://HOST:PORT``).

    Args:
        url: the server's address.
        token: the server's token; None reads ``PRIGO_SERVER_TOKEN`` (unset: no token).
        timeout_s: seconds to wait for one reply.
        connect_timeout_s: seconds to wait for the connection and the handshake.
    """

    def __init__(self, url: str, token: Optional[str] = None, timeout_s: float = DEFAULT_TIMEOUT_S,
                 connect_timeout_s: float = 10.0, max_message_bytes: int = protocol.MAX_MESSAGE_BYTES) -> None:
        if not url.startswith("ws://") and not url.startswith("wss://"):
            raise ConfigError(f"a policy server address is ws://HOST:PORT, got {url!r}")
        if not timeout_s > 0 or not connect_timeout_s > 0:
            raise ConfigError("timeouts must be > 0")
        self.url = url
        self.token = token if token is not None else os.environ.get(TOKEN_ENV)
        self.timeout_s, self.connect_timeout_s, self.max_bytes = timeout_s, connect_timeout_s, max_message_bytes
        self._ws: Any = None
        hello = self._request({"type": "hello"})
        if hello.get("type") != "hello" or hello.get("protocol") != protocol.PROTOCOL_VERSION:
            raise ServerError(f"{url} speaks protocol {hello.get('protocol')!r}, this client {protocol.PROTOCOL_VERSION}")
        self.info: Dict[str, Any] = hello
        self.identity: Dict[str, Any] = dict(hello["identity"])
        self.horizon = int(hello["horizon"])
        self.action_dim = int(hello["action_dim"])
        self.spec = check_spec({k: tuple(v) for k, v in hello["observation"].items()})
        self._observed: Deque[Dict[str, np.ndarray]] = deque(maxlen=max(1, int(hello["n_obs_steps"])))

    def fork(self) -> "RemotePolicy":
        """The same server over a new connection (its own episode state)."""
        return RemotePolicy(self.url, self.token, self.timeout_s, self.connect_timeout_s, self.max_bytes)

    # --------------------------------------------------------------- transport
    def _connect(self) -> None:
        from websockets.exceptions import InvalidStatus, WebSocketException
        from websockets.sync.client import connect

        headers = {"Authorization": f"Bearer {self.token}"} if self.token else None
        try:
            self._ws = connect(self.url, additional_headers=headers, open_timeout=self.connect_timeout_s,
                               max_size=2 * self.max_bytes, compression=None, proxy=None, ping_interval=None, legacy=True,
                               close_timeout=1.0)
        except InvalidStatus as e:
            code = e.response.status_code
            why = "the token was refused" if code == 401 else f"the handshake was answered with HTTP {code}"
            raise ServerError(f"policy server {self.url}: {why}") from None
        except (OSError, TimeoutError, WebSocketException) as e:
            raise ServerError(f"policy server {self.url} cannot be reached: {type(e).__name__}: {e}") from None

    def close(self) -> None:
        if self._ws is not None:
            try:
                self._ws.close()
            finally:
                self._ws = None

    def _request(self, msg: Dict[str, Any]) -> Dict[str, Any]:
        from websockets.exceptions import ConnectionClosed

        if self._ws is None:
            self._connect()
        try:
            self._ws.send(protocol.encode(msg))
            frame = self._ws.recv(timeout=self.timeout_s)
        except TimeoutError:
            self.close()
            raise ServerError(f"policy server {self.url} did not answer a {msg['type']} request within {self.timeout_s:g} s") from None
        except ConnectionClosed as e:
            self._ws = None
            rcvd = e.rcvd
            how = f"code {rcvd.code}{': ' + rcvd.reason if rcvd.reason else ''}" if rcvd else "no close frame: the server died or the network failed"
            raise ServerError(f"policy server {self.url} closed the connection during a {msg['type']} request ({how})") from None
        reply = protocol.decode(frame, 2 * self.max_bytes)
        if reply["type"] == "error":
            name, message = str(reply.get("error")), str(reply.get("message"))
            cls = getattr(errors, name, None) if name in errors.__all__ else None
            raise (cls or ServerError)(f"policy server: {message}" if cls else f"policy server: {name}: {message}")
        return reply

    # ------------------------------------------------------------ ChunkPolicy
    def reset(self, obs: Any) -> None:
        if self._ws is None:
            self._connect()
        self._observed.clear()
        self._request({"type": "reset", "obs": features(obs, self.spec)})

    def observe(self, obs: Any) -> None:
        # Only the last n_obs_steps reach the server's history; older ones would be pushed out.
        self._observed.append(features(obs, self.spec))

    def sample_chunk(self, obs, instruction, noise, seed, guidance=None, target=None, prev_width=1.0):
        msg: Dict[str, Any] = {
            "type": "chunk", "observed": list(self._observed), "obs": features(obs, self.spec),
            "instruction": str(instruction), "noise": np.asarray(noise, dtype=np.float32), "seed": int(seed),
            "guidance": None if guidance is None else guidance.__reduce__()[1][0],  # the core's JSON state
            "target": None if target is None else np.asarray(target, dtype=np.float64),
            "prev_width": float(prev_width),
        }
        self._observed.clear()
        reply = self._request(msg)
        chunk = np.asarray(reply["chunk"], dtype=np.float64)
        self.last_server_ms = float(reply.get("server_ms", 0.0))
        return chunk, {k: np.asarray(v) for k, v in reply.get("stats", {}).items()}
