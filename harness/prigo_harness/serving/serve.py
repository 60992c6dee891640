"""`python -m prigo_harness serve`: a policy server (run it from the policy environment).

    .venv-policy/bin/python -m prigo_harness serve --lerobot DIR [--sampler ddim --steps 10]
    .venv-policy/bin/python -m prigo_harness serve --policy MODULE:FACTORY
        [--host 127.0.0.1] [--port 8765] [--threads 1] [--max-message-bytes N]

``--lerobot`` serves a LeRobot DiffusionPolicy from its ``from_pretrained`` folder;
``--policy`` any :class:`~prigo_harness.serving.server.ServedPolicy` a factory returns
(``prigo_harness.serving.torch_example:make`` is a plain-torch one). A host other than
loopback needs ``PRIGO_SERVER_TOKEN``. Once listening it prints one line,
``serving <policy> on ws://HOST:PORT`` (``--port 0`` picks a free port). Bad input
exits with code 2.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from typing import Any, List, Optional

from ..cli import command_parser
from ..errors import ConfigError, PriGoError
from . import protocol
from .server import TOKEN_ENV, PolicyServer


def parser() -> argparse.ArgumentParser:
    p = command_parser("serve", "Serve a sampling policy over WebSocket.")
    what = p.add_mutually_exclusive_group(required=True)
    what.add_argument("--lerobot", metavar="DIR", help="a LeRobot DiffusionPolicy from_pretrained folder")
    what.add_argument("--policy", metavar="MODULE:FACTORY", help="a factory returning a ServedPolicy")
    p.add_argument("--sampler", choices=("ddpm", "ddim"), help="LeRobot: override the checkpoint's scheduler type")
    p.add_argument("--steps", type=int, help="LeRobot: override the inference steps")
    p.add_argument("--host", default="127.0.0.1", help=f"bind address (others than loopback need {TOKEN_ENV})")
    p.add_argument("--port", type=int, default=8765, help="port (0: any free one)")
    p.add_argument("--threads", type=int, default=1, help="torch intra-op threads")
    p.add_argument("--max-message-bytes", type=int, default=protocol.MAX_MESSAGE_BYTES, help="largest message accepted")
    return p


def load_served(args: argparse.Namespace) -> Any:
    if args.lerobot:
        from .lerobot_policy import LeRobotDiffusion

        return LeRobotDiffusion.load(args.lerobot, sampler=args.sampler, steps=args.steps)
    module, _, name = args.policy.partition(":")
    if not name:
        raise ConfigError(f"--policy expects MODULE:FACTORY, got {args.policy!r}")
    try:
        factory = getattr(importlib.import_module(module), name)
    except (ImportError, AttributeError) as e:
        raise ConfigError(f"--policy {args.policy}: {e}") from None
    return factory()


def main(argv: Optional[List[str]] = None) -> int:
    args = parser().parse_args(argv)
    try:
        if args.threads < 1:
            raise ConfigError(f"--threads must be >= 1, got {args.threads}")
        if args.steps is not None and args.steps < 1:
            raise ConfigError(f"--steps must be >= 1, got {args.steps}")
        try:
            import torch

            torch.set_num_threads(args.threads)
        except ImportError:  # a policy without torch
            pass
        served = load_served(args)
        server = PolicyServer(served, args.host, args.port, os.environ.get(TOKEN_ENV) or None, args.max_message_bytes)
    except (PriGoError, OSError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(f"serving {served.identity().get('policy', type(served).__name__)} on {server.url}", flush=True)
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        pass
    finally:
        server.close()
    return 0
