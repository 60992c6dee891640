"""A quiet console: robosuite's log records below ERROR go to a log file, not stderr.

robosuite logs through one logger (``robosuite_logs``) with its own console handler:
five warnings at import (no private macro file, robosuite_models, mink) and INFO lines
per env. In a benchmark they break into the progress bar in every worker. The filter
installed here (by :mod:`prigo_harness.envs`, before robosuite is first imported) keeps
ERROR and above on the console and appends the rest to the file named by
``PRIGO_LOG`` (the run folder's ``run.log``; held in memory until a file is set, up to
a bound). ``PRIGO_VERBOSE=1`` (``run --verbose``) leaves robosuite's logging alone.
Worker processes inherit both variables, so they route their records to the same file.

Example:
    >>> import logging
    >>> from prigo_harness import console
    >>> console.route_robosuite_logs()
    >>> logging.getLogger("robosuite_logs").filter(logging.makeLogRecord({"levelno": logging.INFO}))
    False
"""

from __future__ import annotations

import logging
import os
from pathlib import Path
from typing import List, Optional

LOGGER = "robosuite_logs"
LOG_ENV = "PRIGO_LOG"
VERBOSE_ENV = "PRIGO_VERBOSE"
MAX_BUFFERED = 1000


class _Divert(logging.Filter):
    """Passes ERROR and above; appends lower records to ``$PRIGO_LOG`` (or buffers them)."""

    def __init__(self) -> None:
        super().__init__()
        self.buffer: List[str] = []

    def filter(self, record: logging.LogRecord) -> bool:
        if record.levelno >= logging.ERROR:
            return True
        line = f"[robosuite {record.levelname} pid {os.getpid()}] {record.getMessage()}"
        path = os.environ.get(LOG_ENV)
        if path:
            self._append(Path(path), [*self.buffer, line])
            self.buffer.clear()
        elif len(self.buffer) < MAX_BUFFERED:
            self.buffer.append(line)
        return False

    @staticmethod
    def _append(path: Path, lines: List[str]) -> None:
        try:
            with open(path, "a") as f:
                f.write("".join(f"{ln}\n" for ln in lines))
        except OSError:  # a log line is never worth an episode
            pass


_FILTER: Optional[_Divert] = None


def route_robosuite_logs() -> None:
    """Installs the filter (idempotent; a no-op under ``PRIGO_VERBOSE=1``)."""
    global _FILTER
    if os.environ.get(VERBOSE_ENV) == "1" or _FILTER is not None:
        return
    _FILTER = _Divert()
    logging.getLogger(LOGGER).addFilter(_FILTER)


def set_log_file(path: Path, verbose: bool = False) -> None:
    """From now on (and in worker processes started later) records go to ``path``;
    what was buffered so far is written there first. ``verbose`` shows everything."""
    os.environ[LOG_ENV] = str(path)
    if verbose:
        os.environ[VERBOSE_ENV] = "1"
        if _FILTER is not None:
            logging.getLogger(LOGGER).removeFilter(_FILTER)
        return
    if _FILTER is not None and _FILTER.buffer:
        _FILTER._append(path, _FILTER.buffer)
        _FILTER.buffer.clear()
