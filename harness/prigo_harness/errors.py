"""The exception hierarchy of prigo-harness.

Every error the harness raises on bad input derives from :class:`PriGoError`, so a
caller can catch one class. The native core's error enums (``prigo_core::Error``) map
one-to-one onto these classes in the bindings (``rust/py/src/errors.rs``).

Example:
    >>> from prigo_harness import errors
    >>> issubclass(errors.ShapeError, errors.PriGoError)
    True
"""

from __future__ import annotations


class PriGoError(Exception):
    """Root of every error raised by prigo-harness."""


class ConfigError(PriGoError, ValueError):
    """An invalid option: unknown name, non-positive threshold or temperature, bad range."""


class ShapeError(PriGoError, ValueError):
    """An array with the wrong number of dimensions or the wrong size along one."""


class NonFiniteError(PriGoError, ValueError):
    """A NaN or infinite value where only finite numbers make sense."""


class DenoiserError(PriGoError, RuntimeError):
    """A denoiser callback raised; the original exception is chained as ``__cause__``."""


class CheckpointError(PriGoError, OSError):
    """A missing, truncated, corrupt or mismatched checkpoint file."""


class RecordsError(PriGoError, OSError):
    """A records file that cannot be read or parsed, or that belongs to another config."""


class SimulationError(PriGoError, RuntimeError):
    """The simulator refused a state or an action (for example an unstable physics step)."""


class InternalError(PriGoError, RuntimeError):
    """A bug inside prigo-harness (a caught Rust panic); please report it."""


class ProtocolError(PriGoError, ValueError):
    """A policy-server message that is malformed, oversized or of the wrong shape or type."""


class ServerError(PriGoError, ConnectionError):
    """A policy server that cannot be reached, died, timed out or refused the token."""


__all__ = [
    "PriGoError",
    "ConfigError",
    "ShapeError",
    "NonFiniteError",
    "DenoiserError",
    "CheckpointError",
    "RecordsError",
    "SimulationError",
    "InternalError",
    "ProtocolError",
    "ServerError",
]
