"""The benchmark runner end to end on a real suite env with tiny trained native models:
records, manifest, resume after a kill, error isolation, workers and determinism."""

import json
import shutil

import numpy as np
import pytest
from conftest import SUITE, TINY_PANET, TINY_POLICY, measured
from conftest import run_args as args

from prigo_harness import _core
from prigo_harness.policies.obs import PROPRIO_DIM
from prigo_harness.run.records import RECORDS, read_records
from prigo_harness.run.runner import main


def test_records_manifest_and_tables(serial_run):
    recs = read_records(serial_run / RECORDS)
    assert len(recs) == 4
    assert {(r["task"], r["arm"]) for r in recs} == {(0, "nopg"), (0, "pg"), (3, "nopg"), (3, "pg")}
    for r in recs:
        assert r["steps"] == 24 and r["chunks"] == 3 and sum(r["label_hist"]) == 24
        # 3 training steps on noise cannot finish a task in 24 steps: a success would be a bug.
        assert r["success"] is False and "error" not in r
    pg = [r for r in recs if r["arm"] == "pg"]
    assert all(np.sum(r["confusion"]) == 24 and "loss_before" in r for r in pg)
    man = json.loads((serial_run / "manifest.json").read_text())
    assert man["protocol"]["step_budgets"] == {SUITE: 24} and man["protocol"]["n_action_steps"] == 8
    assert set(man["versions"]) >= {"mujoco", "robosuite", "prigo"}
    md = (serial_run / "tables" / "tables.md").read_text()
    assert "Success rate" in md and (serial_run / "tables" / "success.csv").exists()
    assert (serial_run / "tables" / "success.png").exists() and (serial_run / "tables" / "timeline.png").exists()


def test_same_config_same_records(serial_run, checkpoints, tmp_path):
    assert main(args(tmp_path / "again", checkpoints, "--workers", "1")) == 0
    assert measured(read_records(tmp_path / "again" / RECORDS)) == measured(read_records(serial_run / RECORDS))


def test_two_workers_equal_serial_and_keep_the_console_quiet(serial_run, checkpoints, tmp_path, capfd):
    capfd.readouterr()
    assert main(args(tmp_path / "pool", checkpoints, "--workers", "2")) == 0
    assert measured(read_records(tmp_path / "pool" / RECORDS)) == measured(read_records(serial_run / RECORDS))
    # The spawned workers import robosuite afresh: its warnings go to run.log, not the console.
    err = capfd.readouterr().err
    assert "robosuite WARNING" not in err and "robosuite INFO" not in err
    assert "No private macro file found" in (tmp_path / "pool" / "run.log").read_text()
    assert "config " + json.loads((tmp_path / "pool" / "manifest.json").read_text())["config_hash"] in err  # the header


def test_resume_after_a_kill_loses_and_duplicates_nothing(serial_run, checkpoints, tmp_path):
    out = tmp_path / "killed"
    shutil.copytree(serial_run, out)
    lines = (out / RECORDS).read_text().splitlines(keepends=True)
    # A kill mid-write: two whole records and half of the third.
    (out / RECORDS).write_text("".join(lines[:2]) + lines[2][: len(lines[2]) // 2])
    assert main(args(out, checkpoints, "--workers", "1", "--resume")) == 0
    assert measured(read_records(out / RECORDS)) == measured(read_records(serial_run / RECORDS))
    assert (out / RECORDS).read_text().count("\n") == 4


def test_refusals_exit_2_and_change_nothing(serial_run, checkpoints, tmp_path, capsys):
    before = (serial_run / RECORDS).read_text()
    assert main(args(serial_run, checkpoints, "--workers", "1")) == 2  # exists, no --resume
    assert main(args(serial_run, checkpoints, "--workers", "1", "--resume", "--seed", "5")) == 2  # other config
    assert "another config" in capsys.readouterr().err
    assert (serial_run / RECORDS).read_text() == before
    for bad in (["--profile", "weekly"], ["--suites", "libero_goals"], ["--policies", "ppo"], ["--arms", "cfg"], ["--tasks", "99"]):
        assert main(args(tmp_path / "bad", checkpoints) + bad) == 2
    assert main(args(tmp_path / "nockpt", tmp_path / "nowhere")) == 2


def test_an_episode_error_is_recorded_and_the_run_goes_on(checkpoints, tmp_path, monkeypatch):
    from prigo_harness.run import worker

    real = worker.Worker._episode

    def flaky(self, key, tap=None):
        if key.task == 3 and key.arm == "pg":
            raise RuntimeError("simulated crash")
        return real(self, key, tap)

    monkeypatch.setattr(worker.Worker, "_episode", flaky)
    assert main(args(tmp_path / "err", checkpoints, "--workers", "1", "--executor", "serial")) == 0
    recs = read_records(tmp_path / "err" / RECORDS)
    errs = [r for r in recs if "error" in r]
    assert len(recs) == 4 and len(errs) == 1
    assert errs[0]["error"]["type"] == "RuntimeError" and "simulated crash" in errs[0]["error"]["traceback"]
    assert "(1 err)" in (tmp_path / "err" / "tables" / "tables.md").read_text()


def test_chains_run_records_completed_subtasks_and_table(tmp_path):
    """A chain run end to end: one chain per arm, the chains table (Table 3 layout)."""
    import gymnasium as gym

    from prigo_harness.envs import CHAIN_SUITE, env_id
    from prigo_harness.policies.obs import state_vector

    env = gym.make(env_id(CHAIN_SUITE), chain=0)
    obs, info = env.reset(seed=0)
    obs_dim = PROPRIO_DIM + len(obs["object_state"])
    env.close()
    root = tmp_path / "ckpt"
    (root / CHAIN_SUITE).mkdir(parents=True)
    rng = np.random.default_rng(1)
    states = rng.normal(size=(40, obs_dim))
    assert state_vector(obs, len(obs["object_state"])).shape == (obs_dim,)
    actions = np.clip(rng.normal(size=(40, 7)) * 0.5, -1, 1)
    ends, instr = [20, 40], [info["instruction"], "push the red block to the left"]
    _core.train_policy(states, actions, ends, instr, kind="flow", out=str(root / CHAIN_SUITE / "fp"), config=TINY_POLICY, steps=2, batch_size=8)
    _core.train_panet(states, actions, ends, instr, out=str(root / CHAIN_SUITE / "panet_full"), thresholds=(0.1, 0.15, 0.5), config=TINY_PANET, steps=2, batch_size=8)
    out = tmp_path / "run"
    assert main(["--suites", CHAIN_SUITE, "--chains", "1", "--policies", "fp", "--step-budget", "16", "--workers", "1",
                 "--out", str(out), "--checkpoints", str(root), "--no-progress"]) == 0
    recs = read_records(out / RECORDS)
    assert {r["arm"] for r in recs} == {"nopg", "pg"} and all(r["chain"] == 0 and "error" not in r for r in recs)
    # The untrained policy finishes no subtask: each subtask's budget of 16 steps runs out.
    assert [(r["completed"], r["steps"]) for r in recs] == [(0, 16), (0, 16)]
    md = (out / "tables" / "tables.md").read_text()
    zero = " | ".join(["0.0 [0.0, 0.0]"] * 5)
    assert f"| fp | w/ PG | {zero} | 0.00 [0.00, 0.00] | 1 |" in md and "Avg. Len." in md


def test_guidance_overrides_reach_the_manifest_or_exit_2(checkpoints, tmp_path):
    out = tmp_path / "eta"
    assert main(args(out, checkpoints, "--tasks", "0", "--guidance", "eta=0.5", "--guidance", "temperature=0.25")) == 0
    g = json.loads((out / "manifest.json").read_text())["config"]["guidance"]
    assert g["eta"] == 0.5 and g["temperature"] == 0.25 and g["scores"] == "paper"  # the rest from the profile
    assert g["repeats"] == 1 and g["window"] == [0.0, 1.0]  # every setting is in the manifest, typed


@pytest.mark.parametrize("bad, message", [
    (["--guidance", "eta=-1"], "eta must be finite and >= 0"),
    (["--guidance", "eta=abc"], "guidance.eta must be a number, got 'abc'"),
    (["--guidance", "eta=nan"], "guidance.eta must be finite"),
    (["--guidance", "temperature=0"], "temperature"),
    (["--guidance", "window=0.5"], "guidance.window must have 2 values"),
    (["--guidance", "bogus=1"], "unknown guidance keys ['bogus']"),
    (["--guidance", "eta"], "--guidance expects KEY=VALUE"),
    (["--episodes", "x"], "n_init_states must be an integer, got 'x'"),
    (["--episodes", "0"], "n_init_states must be an integer >= 1"),
    (["--seed", "-1"], "seeds must be non-negative"),
    (["--tasks", "0,99"], "libero_goal has tasks 0..9, asked for [99]"),
    (["--policies", "dp,xx"], "unknown policies ['xx']"),
    (["--workers", "0"], "workers must be an integer >= 1"),
    (["--stepping", "fast"], "unknown stepping 'fast'"),
])
def test_bad_values_exit_2_with_a_message_and_write_nothing(checkpoints, tmp_path, capsys, bad, message):
    assert main(args(tmp_path / "bad", checkpoints, *bad)) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err, err
    assert not (tmp_path / "bad").exists()


def test_stepping_is_part_of_the_config_and_both_give_the_same_outcomes(serial_run, checkpoints, tmp_path):
    out = tmp_path / "robosuite"
    assert main(args(out, checkpoints, "--workers", "1", "--stepping", "robosuite")) == 0
    ma, mb = (json.loads((d / "manifest.json").read_text()) for d in (serial_run, out))
    assert (ma["config"]["stepping"], mb["config"]["stepping"]) == ("native", "robosuite")
    assert ma["config_hash"] != mb["config_hash"]
    outcome = lambda d: sorted((r["task"], r["arm"], r["success"], r["steps"]) for r in read_records(d / RECORDS))  # noqa: E731
    assert outcome(out) == outcome(serial_run)
    assert main(args(tmp_path / "bad", checkpoints, "--stepping", "fast")) == 2
