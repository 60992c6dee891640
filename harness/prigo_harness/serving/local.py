"""`run` in one command through the policy server: ``--policies NAME=lerobot-server:DIR``
starts a local policy server for the LeRobot checkpoint ``DIR`` in the policy
environment (torch) before the run and stops it after; the run itself then sees
``NAME=ws://127.0.0.1:PORT`` like any served policy (the manifest records that address
and the policy's identity). ``NAME=lerobot:DIR`` runs the same checkpoint natively in
the harness process instead (:mod:`prigo_harness.policies.lerobot_native`); the server
remains the path for what the native loader refuses (image features).
"""

from __future__ import annotations

import dataclasses
import os
import subprocess
import tempfile
import threading
import time
from pathlib import Path
from typing import Any, List, Optional

from ..errors import ConfigError, ServerError
from ..policies.external import SERVER

#: The policy environment's interpreter (scripts/setup.sh creates it).
POLICY_PYTHON = Path(__file__).resolve().parents[3] / ".venv-policy" / "bin" / "python"
#: ``NAME=lerobot-server:DIR``: a server this process starts.
LOCAL = SERVER
START_TIMEOUT_S = 180.0


class LocalServers:
    """The servers a run started; :meth:`close` stops them."""

    def __init__(self) -> None:
        self.procs: List[subprocess.Popen] = []

    def start(self, cfg: Any) -> Any:
        """``cfg`` with each ``lerobot-server:DIR`` entry replaced by the address of a server started for it."""
        if not any(url.startswith(LOCAL) for url in cfg.server_map.values()):
            return cfg
        if not POLICY_PYTHON.is_file():
            raise ConfigError(f"{LOCAL}DIR needs the policy environment at {POLICY_PYTHON} (bash scripts/setup.sh)")
        entries = []
        for name, url in cfg.server_map.items():
            if url.startswith(LOCAL):
                url = self._serve(url[len(LOCAL):])
            entries.append(f"{name}={url}")
        return dataclasses.replace(cfg, servers=tuple(entries))

    def _serve(self, checkpoint: str) -> str:
        env = {**os.environ, "HF_HUB_OFFLINE": "1", "OMP_NUM_THREADS": "1"}
        log = tempfile.TemporaryFile("w+")  # the server's stderr: read back if it fails to start
        proc = subprocess.Popen([str(POLICY_PYTHON), "-m", "prigo_harness", "serve", "--lerobot", checkpoint, "--port", "0"],
                                stdout=subprocess.PIPE, stderr=log, text=True, env=env)
        self.procs.append(proc)
        found: List[str] = []

        def read() -> None:  # drained to the end, so the server never blocks on a full pipe
            for line in proc.stdout:  # LeRobot prints while loading; the server's line comes last
                if line.startswith("serving ") and not found:
                    found.append(line.split(" on ")[-1].strip())

        reader = threading.Thread(target=read, daemon=True)
        reader.start()
        t0 = time.monotonic()
        while not found and proc.poll() is None and time.monotonic() - t0 < START_TIMEOUT_S:
            time.sleep(0.1)
        if not found:
            proc.kill()
            proc.wait(10)
            log.seek(0)
            raise ServerError(f"the local server for {checkpoint} did not start:\n{log.read()[-2000:]}")
        return found[0]

    def close(self, timeout: Optional[float] = 10.0) -> None:
        for p in self.procs:
            if p.poll() is None:
                p.terminate()
                try:
                    p.wait(timeout)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait()
        self.procs = []
