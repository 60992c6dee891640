"""`run --executor ray` against a real Ray cluster started on loopback for this module:
records equal to a serial run, a SIGKILLed worker costing only a retry, and bad
addresses refused with exit code 2 before anything is written."""

import os
import secrets
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import measured, run_args

# Loopback only: without this Ray advertises (and connects to) the machine's external
# address. Ray reads it once, at import, so it is set before the import below.
os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")
ray = pytest.importorskip("ray")

from prigo_harness.errors import ConfigError  # noqa: E402
from prigo_harness.run.executors.ray import explain_connect_error, parse_address  # noqa: E402
from prigo_harness.run.records import RECORDS, read_records  # noqa: E402
from prigo_harness.run.runner import main  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Cluster:
    def __init__(self, address: str, env: dict) -> None:
        self.address = address
        self.env = env


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """`ray start --head` on a free loopback port with 2 CPUs and a fresh auth token.

    Started with --block and stopped by signalling that process, which takes down its
    own GCS, raylet and workers: `ray stop --force` would also kill every other Ray
    instance on the machine."""
    port = free_port()
    token = secrets.token_hex(32)  # Ray 2.61 requires token auth; driver and nodes share it
    env = dict(os.environ, RAY_AUTH_TOKEN=token, RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER="0")
    log = tmp_path_factory.mktemp("ray") / "head.log"
    ray_bin = str(Path(sys.executable).with_name("ray"))
    cmd = [ray_bin, "start", "--head", "--port", str(port), "--num-cpus", "2", "--include-dashboard=false",
           "--disable-usage-stats", "--block"]
    with open(log, "w") as f:
        head = subprocess.Popen(cmd, env=env, stdout=f, stderr=subprocess.STDOUT, start_new_session=True)
    try:
        deadline = time.monotonic() + 60
        while "Ray runtime started" not in log.read_text():
            if head.poll() is not None or time.monotonic() > deadline:
                pytest.fail(f"ray start failed:\n{log.read_text()[-3000:]}")
            time.sleep(0.2)
        with pytest.MonkeyPatch.context() as mp:
            mp.setenv("RAY_AUTH_TOKEN", token)  # for the drivers run in this process
            yield Cluster(f"127.0.0.1:{port}", env)
    finally:
        head.send_signal(signal.SIGTERM)
        try:
            head.wait(timeout=30)
        except subprocess.TimeoutExpired:
            os.killpg(head.pid, signal.SIGKILL)  # its own process group only
            head.wait()


def test_ray_run_equals_serial(cluster, serial_run, checkpoints, tmp_path):
    out = tmp_path / "ray"
    assert main(run_args(out, checkpoints, "--workers", "2", "--executor", "ray", "--address", cluster.address)) == 0
    recs = read_records(out / RECORDS)
    assert len(recs) == 4 and measured(recs) == measured(read_records(serial_run / RECORDS))
    assert (out / "tables" / "tables.md").exists()
    assert not ray.is_initialized()  # disconnected at the end


def test_without_address_a_local_instance_is_started_and_shut_down(serial_run, checkpoints, tmp_path):
    out = tmp_path / "local"
    assert main(run_args(out, checkpoints, "--workers", "1", "--executor", "ray")) == 0
    assert measured(read_records(out / RECORDS)) == measured(read_records(serial_run / RECORDS))
    assert not ray.is_initialized()


def actor_pids(state: str) -> list:
    """Pids of this machine's episode actors whose process title is `state`
    (Ray titles a worker ``ray::Class`` when idle, ``ray::Class.method`` while in it)."""
    pids = []
    for p in Path("/proc").iterdir():
        if p.name.isdigit():
            try:
                title = (p / "cmdline").read_bytes().split(b"\0")[0].decode(errors="replace").strip()
            except OSError:
                continue
            if title == f"ray::EpisodeActor{state}":
                pids.append(int(p.name))
    return pids


def test_a_killed_worker_costs_only_a_retry(cluster, serial_run, checkpoints, tmp_path):
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "prigo_harness", "run",
           *run_args(out, checkpoints, "--workers", "2", "--executor", "ray", "--address", cluster.address)]
    driver = subprocess.Popen(cmd, env=cluster.env, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    killed = None
    try:
        deadline = time.monotonic() + 90
        while killed is None and driver.poll() is None and time.monotonic() < deadline:
            running = actor_pids(".run")  # a worker in the middle of an episode
            if running:
                killed = running[0]
                os.kill(killed, signal.SIGKILL)
            time.sleep(0.01)
        log, _ = driver.communicate(timeout=120)
    finally:
        if driver.poll() is None:
            driver.kill()
    assert killed is not None, f"no episode was seen running:\n{log[-3000:]}"
    assert driver.returncode == 0, log[-3000:]
    recs = read_records(out / RECORDS)
    assert len(recs) == 4, "lost or duplicated episodes"
    assert measured(recs) == measured(read_records(serial_run / RECORDS))
    assert not any("error" in r for r in recs)


def test_an_actor_out_of_restarts_has_its_episodes_resubmitted(cluster, serial_run, checkpoints, tmp_path, monkeypatch):
    """No Ray restarts: the driver itself moves the lost episodes to the surviving actor."""
    import threading

    from prigo_harness.run.executors import ray as executor_ray

    monkeypatch.setattr(executor_ray, "MAX_RESTARTS", 0)
    monkeypatch.setattr(executor_ray, "MAX_TASK_RETRIES", 0)
    killed = []

    def killer() -> None:
        deadline = time.monotonic() + 90
        while not killed and time.monotonic() < deadline:
            running = actor_pids(".run")
            if running:
                os.kill(running[0], signal.SIGKILL)
                killed.append(running[0])
            time.sleep(0.01)

    t = threading.Thread(target=killer, daemon=True)
    t.start()
    out = tmp_path / "resubmitted"
    assert main(run_args(out, checkpoints, "--workers", "2", "--executor", "ray", "--address", cluster.address)) == 0
    t.join(timeout=5)
    assert killed
    recs = read_records(out / RECORDS)
    assert len(recs) == 4 and measured(recs) == measured(read_records(serial_run / RECORDS))


def test_unreachable_address_is_exit_2_and_writes_nothing(checkpoints, tmp_path, capsys):
    out = tmp_path / "nowhere"
    t = time.monotonic()
    code = main(run_args(out, checkpoints, "--executor", "ray", "--address", "127.0.0.1:1", "--connect-timeout", "2"))
    assert code == 2 and time.monotonic() - t < 20
    assert "no Ray cluster reachable at 127.0.0.1:1" in capsys.readouterr().err
    assert not (out / RECORDS).exists() and not out.exists()


def test_a_port_that_never_answers_as_ray_is_exit_2(checkpoints, tmp_path, capsys):
    """Something listens but is no Ray head: bounded by --connect-timeout, no hang."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        addr = f"127.0.0.1:{s.getsockname()[1]}"
        code = main(run_args(tmp_path / "mute", checkpoints, "--executor", "ray", "--address", addr, "--connect-timeout", "4"))
    assert code == 2
    err = capsys.readouterr().err
    assert addr in err and ("no Ray cluster answered" in err or "cannot connect" in err)
    assert not (tmp_path / "mute").exists()


def test_address_without_ray_and_bad_addresses_are_exit_2(checkpoints, tmp_path, capsys):
    assert main(run_args(tmp_path / "a", checkpoints, "--address", "127.0.0.1:6379")) == 2
    assert "--executor ray" in capsys.readouterr().err
    assert main(run_args(tmp_path / "b", checkpoints, "--executor", "ray", "--address", "headnode")) == 2
    assert "HOST:PORT" in capsys.readouterr().err
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()


def test_version_mismatch_is_a_config_error():
    text = ("Traceback (most recent call last):\n  ...\nRuntimeError: Version mismatch: The cluster was started with:\n"
            "    Ray: 2.60.0\n    Python: 3.12.1\nThis process on node 10.0.0.2 was started with:\n"
            "    Ray: 2.61.0\n    Python: 3.11.7\n")
    e = explain_connect_error("10.0.0.1:6379", text)
    assert isinstance(e, ConfigError)
    assert "version mismatch" in str(e) and "Ray: 2.60.0" in str(e) and "Python: 3.11.7" in str(e)
    assert parse_address("[::1]:6379") == ("::1", 6379)
    with pytest.raises(ConfigError):
        parse_address("10.0.0.1:notaport")
