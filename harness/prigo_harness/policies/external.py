"""The policies a run names by an address (``--policies NAME=ADDRESS``, the ``servers``
field of :class:`~prigo_harness.run.config.RunConfig`):

* ``lerobot:DIR`` — a LeRobot DiffusionPolicy checkpoint run natively in this process
  (:class:`~prigo_harness.policies.lerobot_native.LeRobotNativePolicy`; no torch);
* ``ws://HOST:PORT`` (or ``wss://``) — a policy server
  (:class:`~prigo_harness.serving.client.RemotePolicy`);
* ``lerobot-server:DIR`` — a server that ``run`` itself starts for the checkpoint in the
  policy environment (:mod:`prigo_harness.serving.local`) and replaces by its ``ws://``
  address before any policy is opened.

Both kinds are chunk policies with an ``identity`` (what the manifest records and
``--resume`` checks) and ``horizon`` / ``action_dim``.

Example:
    >>> from prigo_harness.policies.external import open_policy
    >>> open_policy("lerobot-server:somewhere")
    Traceback (most recent call last):
    ...
    prigo_harness.errors.ConfigError: lerobot-server:somewhere is started by `run` (serving.local) before policies are opened
"""

from __future__ import annotations

from typing import Any

from ..errors import ConfigError
from .lerobot_native import SCHEME as NATIVE

#: ``NAME=lerobot-server:DIR``: a local policy server that ``run`` starts and stops.
SERVER = "lerobot-server:"
#: Address prefixes a ``servers`` entry may have.
SCHEMES = ("ws://", "wss://", NATIVE, SERVER)


def open_policy(address: str) -> Any:
    """The chunk policy at ``address`` (a native LeRobot checkpoint or a server)."""
    if address.startswith(NATIVE):
        from .lerobot_native import LeRobotNativePolicy

        return LeRobotNativePolicy.load(address[len(NATIVE):])
    if address.startswith(SERVER):
        raise ConfigError(f"{address} is started by `run` (serving.local) before policies are opened")
    from ..serving.client import RemotePolicy

    return RemotePolicy(address)
