"""Fault injection for the process-pool tests: module-level functions a spawned worker
can import (the tests folder is on its sys.path) and run on its fresh Worker."""

import os
import signal


def poison_pg_of_task_3(worker):
    """The PG episode of task 3 takes its worker process down with SIGKILL, every time."""
    run = worker.run

    def run_or_die(key):
        if key.task == 3 and key.arm == "pg":
            import sys

            print("poison episode: the worker kills itself", file=sys.stderr, flush=True)
            os.kill(os.getpid(), signal.SIGKILL)
        return run(key)

    worker.run = run_or_die


def die_at_start(worker):
    """Every worker dies before it is ready: a broken install, no episode to blame."""
    os._exit(7)
