"""The policy server's wire format: msgpack maps, numpy arrays as raw buffers (the
openpi convention), never pickle.

A message is one binary WebSocket frame holding a msgpack map with a string ``type``.
An array travels as the map ``{"__nd__": True, "dtype": "<f4", "shape": [16, 7],
"data": <bytes>}``; decoding checks the dtype against a short list of plain numeric
types (no object arrays), the dimensions against :data:`MAX_DIMS` and the byte count
against the shape, so a hostile frame can neither run code nor allocate more than its
own size. Anything else wrong raises :class:`~prigo_harness.errors.ProtocolError`,
which the server turns into an error reply.

Requests (client -> server) and replies:

* ``hello`` -> ``hello``: protocol version, the policy's identity (checkpoint hash,
  library versions), horizon, action dim, observation spec ``{name: shape}``.
* ``reset`` {obs} -> ``ok``: a new episode starts at observation ``obs``.
* ``chunk`` {observed: [obs, ...], instruction, noise (H x A), seed, guidance (the
  core's Guidance as its JSON state, or nil), target (H x C or C, or nil), prev_width}
  -> ``chunk`` {chunk (H' x A, physical units), stats {name: array}, server_ms}:
  ``observed`` are the observations executed since the last request, oldest first.
* any -> ``error`` {error: the exception class, message}.

Example:
    >>> import numpy as np
    >>> from prigo_harness.serving import protocol
    >>> wire = protocol.encode({"type": "chunk", "chunk": np.zeros((2, 3), np.float32)})
    >>> msg = protocol.decode(wire, max_bytes=1 << 20)
    >>> msg["type"], msg["chunk"].shape, msg["chunk"].dtype
    ('chunk', (2, 3), dtype('float32'))
    >>> protocol.decode(b"\\x93\\x01\\x02\\x03", max_bytes=1 << 20)
    Traceback (most recent call last):
    ...
    prigo_harness.errors.ProtocolError: a message must be a map with a string 'type', got list
"""

from __future__ import annotations

from typing import Any, Dict, Mapping, Optional, Sequence, Tuple

import msgpack
import numpy as np

from ..errors import ProtocolError

#: Bumped on any incompatible change of the messages.
PROTOCOL_VERSION = 1
#: Default bound of one message, both directions (a chunk request is a few KiB).
MAX_MESSAGE_BYTES = 4 << 20
#: Most dimensions an array may have, and most elements along one.
MAX_DIMS = 4
MAX_DIM_SIZE = 1 << 16
#: The dtypes an array may have on the wire: plain little-endian numbers only.
WIRE_DTYPES = ("<f4", "<f8", "<i4", "<i8", "|u1", "|b1")
_ND = "__nd__"


def _pack(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        a = np.ascontiguousarray(obj)
        if a.dtype.str not in WIRE_DTYPES:
            a = a.astype(np.float64) if a.dtype.kind == "f" else a
        if a.dtype.str not in WIRE_DTYPES:
            raise ProtocolError(f"arrays of dtype {a.dtype} cannot be sent; use one of {', '.join(WIRE_DTYPES)}")
        # The array's own buffer: msgpack copies it once into the frame (the one encode);
        # the receiver's frombuffer reads the frame's bytes in place (the one decode).
        return {_ND: True, "dtype": a.dtype.str, "shape": list(a.shape), "data": memoryview(a).cast("B") if a.size else b""}
    if isinstance(obj, np.generic):
        return obj.item()
    raise ProtocolError(f"cannot send a {type(obj).__name__}")


def _unpack(m: Dict[Any, Any]) -> Any:
    if m.get(_ND) is not True:
        return m
    dtype, shape, data = m.get("dtype"), m.get("shape"), m.get("data")
    if dtype not in WIRE_DTYPES:
        raise ProtocolError(f"array dtype must be one of {', '.join(WIRE_DTYPES)}, got {dtype!r}")
    if not isinstance(shape, list) or len(shape) > MAX_DIMS or not all(type(d) is int and 0 <= d <= MAX_DIM_SIZE for d in shape):
        raise ProtocolError(f"array shape must be a list of at most {MAX_DIMS} sizes in 0..{MAX_DIM_SIZE}, got {shape!r}")
    if not isinstance(data, bytes):
        raise ProtocolError("array data must be bytes")
    dt = np.dtype(dtype)
    want = int(np.prod(shape, dtype=np.int64)) * dt.itemsize
    if len(data) != want:
        raise ProtocolError(f"array of shape {shape} and dtype {dtype} needs {want} bytes, got {len(data)}")
    return np.frombuffer(data, dtype=dt).reshape(shape)


def encode(msg: Mapping[str, Any]) -> bytes:
    """One message as msgpack bytes (arrays as raw buffers)."""
    return msgpack.packb(msg, default=_pack, use_bin_type=True)


def decode(data: Any, max_bytes: int) -> Dict[str, Any]:
    """A message from one frame; ProtocolError when it is text, too large, not msgpack,
    not a map with a string ``type``, or holds a bad array."""
    if not isinstance(data, (bytes, bytearray)):
        raise ProtocolError("messages are binary msgpack frames, got a text frame")
    if len(data) > max_bytes:
        raise ProtocolError(f"message of {len(data)} bytes exceeds the limit of {max_bytes}")
    try:
        # unpackb bounds every string, binary, array and map by the frame's own length.
        msg = msgpack.unpackb(bytes(data), raw=False, strict_map_key=True, object_hook=_unpack)
    except ProtocolError:
        raise
    except Exception as e:  # msgpack's ExtraData, FormatError, StackError, ValueError, ...
        raise ProtocolError(f"not a msgpack message: {type(e).__name__}: {e}") from None
    if not isinstance(msg, dict) or not isinstance(msg.get("type"), str):
        raise ProtocolError(f"a message must be a map with a string 'type', got {type(msg).__name__}")
    return msg


def field(msg: Mapping[str, Any], name: str, kind: Any, optional: bool = False) -> Any:
    """``msg[name]`` if it is of type ``kind`` (ints are accepted for floats)."""
    if name not in msg or msg[name] is None:
        if optional:
            return None
        raise ProtocolError(f"{msg.get('type')} message lacks {name!r}")
    v = msg[name]
    if kind is float and type(v) is int:
        v = float(v)
    if not isinstance(v, kind) or (kind is int and isinstance(v, bool)):
        raise ProtocolError(f"{name!r} must be {getattr(kind, '__name__', kind)}, got {type(v).__name__}")
    return v


def array(msg: Mapping[str, Any], name: str, shapes: Sequence[Tuple[int, ...]], optional: bool = False) -> Optional[np.ndarray]:
    """``msg[name]`` as a finite float64 array of one of ``shapes``."""
    v = msg.get(name)
    if v is None:
        if optional:
            return None
        raise ProtocolError(f"{msg.get('type')} message lacks {name!r}")
    return checked_array(v, name, shapes)


def checked_image(v: Any, name: str, chw: Tuple[int, ...]) -> np.ndarray:
    """``v`` as an H x W x 3 uint8 image of the policy's (3, H, W) feature (ProtocolError otherwise)."""
    want = (chw[1], chw[2], chw[0])
    if not isinstance(v, np.ndarray) or v.dtype != np.uint8 or tuple(v.shape) != want:
        got = f"{v.dtype} {tuple(v.shape)}" if isinstance(v, np.ndarray) else type(v).__name__
        raise ProtocolError(f"{name!r} must be a uint8 image of shape {want}, got {got}")
    return v


def checked_array(v: Any, name: str, shapes: Sequence[Tuple[int, ...]]) -> np.ndarray:
    """``v`` as a finite float64 array of one of ``shapes`` (ProtocolError otherwise)."""
    if not isinstance(v, np.ndarray) or v.dtype.kind != "f":
        raise ProtocolError(f"{name!r} must be a float array, got {type(v).__name__}{'' if not isinstance(v, np.ndarray) else ' of ' + str(v.dtype)}")
    if tuple(v.shape) not in [tuple(s) for s in shapes]:
        raise ProtocolError(f"{name!r} must have shape {' or '.join(str(tuple(s)) for s in shapes)}, got {tuple(v.shape)}")
    if not np.all(np.isfinite(v)):
        raise ProtocolError(f"{name!r} contains NaN or inf")
    return np.asarray(v, dtype=np.float64)


def error_reply(e: BaseException) -> Dict[str, Any]:
    """The reply to a request that failed: the exception's class name and message."""
    return {"type": "error", "error": type(e).__name__, "message": str(e)}


__all__ = ["PROTOCOL_VERSION", "MAX_MESSAGE_BYTES", "encode", "decode", "field", "array", "checked_array", "error_reply"]
