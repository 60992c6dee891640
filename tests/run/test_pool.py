"""The process pool heals: a killed worker costs a retry of its episode, a poison episode
becomes one error record, and the run goes on with records equal to the serial run's."""

import multiprocessing as mp
import os
import signal
import threading
import time

from conftest import measured
from conftest import run_args as args
from fault_hooks import poison_pg_of_task_3

from prigo_harness.run.config import load
from prigo_harness.run.episodes import episode_keys
from prigo_harness.run.executors.pool import process_pool
from prigo_harness.run.records import RECORDS, read_records
from prigo_harness.run.runner import main


def test_a_worker_killed_mid_run_costs_a_retry_not_the_run(serial_run, checkpoints, tmp_path):
    out = tmp_path / "killed"
    killed = []

    def kill_one_worker_once_a_record_is_in():
        deadline = time.time() + 300
        while time.time() < deadline and not killed:
            records = out / RECORDS
            children = mp.active_children()
            if records.exists() and records.read_text().count("\n") >= 1 and children:
                os.kill(children[0].pid, signal.SIGKILL)
                killed.append(children[0].pid)
            time.sleep(0.05)

    t = threading.Thread(target=kill_one_worker_once_a_record_is_in, daemon=True)
    t.start()
    assert main(args(out, checkpoints, "--workers", "2")) == 0
    t.join(timeout=1)
    assert killed, "no worker was killed"
    assert measured(read_records(out / RECORDS)) == measured(read_records(serial_run / RECORDS))
    assert (out / RECORDS).read_text().count("\n") == 4  # nothing lost, nothing duplicated


def test_a_poison_episode_becomes_one_error_record_and_the_rest_run(serial_run, checkpoints):
    cfg = load("quick", suites=("libero_goal",), tasks=(0, 3), policies=("fp",), step_budget=24)
    recs = list(process_pool(cfg, episode_keys(cfg), 2, str(checkpoints), hook=poison_pg_of_task_3))
    errors = [r for r in recs if r.get("error")]
    assert len(recs) == 4 and len(errors) == 1
    e = errors[0]
    assert (e["task"], e["arm"], e["error"]["type"]) == (3, "pg", "WorkerLost")
    assert "killed by SIGKILL" in e["error"]["traceback"] and "poison episode" in e["error"]["traceback"]
    good = [r for r in recs if not r.get("error")]
    assert measured(good) == measured([r for r in read_records(serial_run / RECORDS) if (r["task"], r["arm"]) != (3, "pg")])


def test_workers_that_die_before_they_are_ready_stop_the_run_with_the_reason(checkpoints):
    import pytest

    from fault_hooks import die_at_start
    from prigo_harness.errors import SimulationError

    cfg = load("quick", suites=("libero_goal",), tasks=(0,), policies=("fp",), step_budget=8)
    with pytest.raises(SimulationError, match="died 3 times before it was ready .exited with code 7."):
        list(process_pool(cfg, episode_keys(cfg), 2, str(checkpoints), hook=die_at_start))
