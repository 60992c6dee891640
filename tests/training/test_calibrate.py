"""`calibrate` on a tiny grid (two settings, one task, one calibration init state, a short
step budget, the tiny checkpoints) and `run --guidance-profile`: the profile it writes
applies exactly the chosen settings; bad grids and init-state ranges exit 2."""

import json

import pytest
from conftest import SUITE, measured, run_args

from prigo_harness.errors import ConfigError
from prigo_harness.run.config import load
from prigo_harness.run.guidance_profile import read_guidance_profile, write_guidance_profile
from prigo_harness.run.records import RECORDS, read_records, records_digest
from prigo_harness.run.runner import main as run_main
from prigo_harness.calibration.calibrate import main, parse_grid


def calibrate_args(out, ckpt, *extra):
    return ["--suites", SUITE, "--tasks", "0", "--policies", "fp", "--arms", "pg", "--grid", "eta=0.5,0.01",
            "--init-states", "1", "--step-budget", "16", "--workers", "1", "--checkpoints", str(ckpt), "--out", str(out), *extra]


@pytest.fixture(scope="module")
def calibration(tmp_path_factory, checkpoints):
    out = tmp_path_factory.mktemp("calibration")
    assert main(calibrate_args(out, checkpoints)) == 0
    return out


def test_tiny_grid_writes_report_plots_and_profile(calibration):
    result = json.loads((calibration / "calibration.json").read_text())
    rows = {r["values"]["eta"]: r for r in result["rows"]}
    assert set(rows) == {0.5, 0.01} and result["rungs"] == [[0, 1]]
    for r in rows.values():
        pg = r["arms"]["pg"]
        assert pg["pairs"] == 1 and pg["errors"] == 0 and pg["won"] + pg["lost"] <= 1
        assert pg["loss_before"] is not None and pg["guided_steps"] > 0
    # The held-out states: every record of every part is on init state 50, none on 0..49.
    parts = sorted((calibration / "parts").iterdir())
    assert [p.name.split("-")[0] for p in parts] == ["fp", "fp", "nopg"]
    assert {r["init_state"] for p in parts for r in read_records(p / RECORDS)} == {50}
    # The rule: the largest pg gain, ties to the smaller eta.
    best = max(rows.values(), key=lambda r: (r["arms"]["pg"]["gain"], -r["values"]["eta"]))
    chosen = read_guidance_profile(str(calibration / "profile.toml"))
    assert chosen["fp"]["eta"] == best["values"]["eta"] and result["chosen"]["fp"] == best["setting"]
    md = (calibration / "calibration.md").read_text()
    assert "Rule: successive halving" in md and "McNemar" in md and md.count("| fp") == 0 and md.count("| 0 | `g") == 2
    assert (calibration / "gain_vs_eta_fp.png").stat().st_size > 1000


def test_resume_reruns_nothing(calibration, checkpoints):
    assert main(calibrate_args(calibration, checkpoints)) == 2  # an existing calibration needs --resume
    assert main(calibrate_args(calibration, checkpoints, "--resume")) == 0
    result = json.loads((calibration / "calibration.json").read_text())
    assert [p["ran"] for p in result["parts"]] == [0, 0, 0]
    # Each part is sealed as a finished run is, after the resume too.
    for part in (calibration / "parts").iterdir():
        sealed = json.loads((part / "manifest.json").read_text())["records_digest"]
        assert sealed == records_digest((part / RECORDS).read_text())


def test_guidance_profile_applies_its_settings(calibration, checkpoints, tmp_path):
    profile = calibration / "profile.toml"
    chosen = read_guidance_profile(str(profile))["fp"]
    eta = chosen["eta"]
    # The same values as flags (which also win over the shipped suites/ profile).
    text = lambda v: ",".join(map(str, v)) if isinstance(v, list) else str(v).lower()  # noqa: E731
    flags = [a for k, v in chosen.items() for a in ("--guidance", f"{k}={text(v)}")]
    assert run_main(run_args(tmp_path / "profiled", checkpoints, "--workers", "1", "--guidance-profile", str(profile))) == 0
    assert run_main(run_args(tmp_path / "flag", checkpoints, "--workers", "1", *flags)) == 0
    profiled = read_records(tmp_path / "profiled" / RECORDS)
    assert measured(profiled) == measured(read_records(tmp_path / "flag" / RECORDS))
    man = json.loads((tmp_path / "profiled" / "manifest.json").read_text())
    assert man["config"]["policy_guidance"][0]["guidance"]["eta"] == eta
    # A profile with another eta changes the guided episodes, not the unguided ones.
    other = tmp_path / "other.toml"
    write_guidance_profile(other, {"fp": {"eta": 3.0, "scores": "calibrated"}})
    assert run_main(run_args(tmp_path / "other", checkpoints, "--workers", "1", "--guidance-profile", str(other))) == 0
    again = read_records(tmp_path / "other" / RECORDS)
    by_arm = lambda recs, arm: measured([r for r in recs if r["arm"] == arm])  # noqa: E731
    assert by_arm(again, "nopg") == by_arm(profiled, "nopg") and by_arm(again, "pg") != by_arm(profiled, "pg")


@pytest.mark.parametrize("extra, message", [
    (["--grid", "etta=0.1"], "unknown grid key 'etta'"),
    (["--grid", "eta=abc"], "grid.eta[0] must be a number, got 'abc'"),
    (["--grid", "window=[[0, 1], [0.5]]"], "grid.window[1] must have 2 values"),
    (["--grid", "scores=paper,fancy"], 'unknown score variant "fancy"'),
    (["--first-init-state", "45", "--init-states", "10"], "mix evaluation"),
    (["--init-states", "11"], "init states 0..59"),
])
def test_bad_grid_or_states_exit_2_and_write_nothing(checkpoints, tmp_path, capsys, extra, message):
    out = tmp_path / "bad"
    args = calibrate_args(out, checkpoints)
    if extra[0] == "--grid":
        args = args[: args.index("--grid")] + args[args.index("--grid") + 2:]
    else:
        args = args[: args.index("--init-states")] + args[args.index("--init-states") + 2:]
    assert main(args + extra) == 2
    assert message in capsys.readouterr().err and not out.exists()


def test_grid_values_are_typed():
    assert parse_grid(["eta=0.1,0.1,1", "window=[[0, 1], [0.5, 1]]", "normalize_grad=true,false"]) == {
        "eta": (0.1, 1.0), "window": ((0.0, 1.0), (0.5, 1.0)), "normalize_grad": (True, False)}
    with pytest.raises(ConfigError, match="no values"):
        parse_grid(["eta=[]"])


def test_bad_guidance_profiles_are_config_errors(tmp_path):
    bad = tmp_path / "bad.toml"
    for text, message in [("[guidance.fp]\neta = 'x'\n", "guidance.fp.eta must be a number"),
                          ("[guidance.fq]\neta = 1\n", "unknown policies ['fq']"),
                          ("eta = 1\n", "expected only [guidance.POLICY] tables"),
                          ("[guidance.fp\n", "not TOML")]:
        bad.write_text(text)
        with pytest.raises(ConfigError, match=message.replace("[", r"\[").replace("(", r"\(")):
            load("quick", suites=(SUITE,), guidance_profile=str(bad))


def test_budget_sizes_a_seeded_subset_that_fits(checkpoints, tmp_path):
    from prigo_harness.calibration.calibrate import setup

    def sized(out):
        cal, _ = setup(["--suites", SUITE, "--tasks", "0", "--policies", "fp", "--arms", "pg", "--grid", "temperature=0.1,0.5",
                        "--grid", "eta=0.01,0.1,1", "--init-states", "4", "--budget-min", "1", "--workers", "1",
                        "--checkpoints", str(checkpoints), "--out", str(out)])
        cal.clock.nopg_s = [10.0, 2.0]  # as if the first rung's unguided run took 5 s per episode
        cal.size_grid(0)
        return cal

    a, b = sized(tmp_path / "a"), sized(tmp_path / "b")
    assert 2 <= len(a.entered) < len(a.settings) == 6
    assert a.projected_s(len(a.entered)) <= 60 < a.projected_s(len(a.entered) + 1)
    assert [s.slug for s in a.entered] == [s.slug for s in b.entered]  # seeded
    assert json.loads((tmp_path / "a" / "plan.json").read_text())["entered"] == [s.slug for s in a.entered]
    a.clock.guided_s = [10.0, 4.0]  # guided episodes turn out cheaper: more settings enter, the first ones stay
    first = list(a.entered)
    a.size_grid(1)
    assert len(a.entered) > len(first) and a.entered[: len(first)] == first


def test_a_kept_worker_pool_runs_config_after_config_like_fresh_runs(checkpoints):
    from prigo_harness.run.episodes import episode_keys
    from prigo_harness.run.executors import serial
    from prigo_harness.run.executors.pool import WorkerPool

    configs = [load("quick", suites=(SUITE,), tasks=(0, 3), policies=("fp",), arms=("pg",), step_budget=16,
                    first_init_state=50, guidance={"eta": eta}) for eta in ("0.01", "3.0", "0.01")]
    pool = WorkerPool(2, str(checkpoints))
    try:
        kept = [measured(pool.run(episode_keys(c), c)) for c in configs]
        assert len(pool.pool.slots) == 2  # the same two processes throughout
    finally:
        pool.close()
    assert kept == [measured(serial(c, episode_keys(c), str(checkpoints))) for c in configs]
    assert kept[0] == kept[2] != kept[1]


def test_calibration_init_states_follow_the_evaluation_ones_by_the_same_rule():
    import numpy as np

    from prigo_harness import envs
    from prigo_harness.envs.scene import TABLE_TOP
    from prigo_harness.envs.init_states import sample_init_state
    from prigo_harness.envs.spec import load_suite

    spec = load_suite(SUITE)
    assert (spec.num_init_states, spec.calibration_init_states, spec.total_init_states) == (50, 10, 60)
    env = envs.gym_env.SuiteEnv(SUITE, 0)
    try:
        s50 = env.init_state(50)
        rule = sample_init_state(env.scene_specs, env.footprints, TABLE_TOP, (spec.seed, 0, 0, 50))
        for name in s50.poses:
            np.testing.assert_array_equal(s50.poses[name], rule.poses[name])
        assert not all(np.allclose(s50.poses[n], env.init_state(49).poses[n]) for n in s50.poses)
    finally:
        env.close()


def test_a_worker_builds_each_policys_own_guidance(tmp_path):
    """One worker serves every policy of a run (process pool, Ray, replay): the guided arms
    of each policy get that policy's settings from the profile."""
    from prigo_harness.run.worker import Worker

    profile = tmp_path / "p.toml"
    write_guidance_profile(profile, {"fp": {"eta": 3.0, "step_rule": "backtracking"}})
    cfg = load("quick", suites=(SUITE,), policies=("dp", "fp"), guidance_profile=str(profile))
    w = Worker(cfg, None)
    assert w.guidance("fp", SUITE, "full").eta == 3.0
    assert w.guidance("dp", SUITE, "full").eta == cfg.guidance.eta


def test_ddpm_is_its_own_kind_and_update_profile_keeps_the_others(checkpoints, tmp_path):
    import shutil

    import numpy as np
    from conftest import OBS_DIM, TINY_POLICY

    from prigo_harness import _core

    ckpt = tmp_path / "ckpt"
    shutil.copytree(checkpoints, ckpt)
    rng = np.random.default_rng(1)  # a tiny DP beside the fixture's FP and PANet
    _core.train_policy(rng.normal(size=(40, OBS_DIM)), np.clip(rng.normal(size=(40, 7)), -1, 1), [20, 40],
                       ["open the top drawer of the cabinet", "press the button"], kind="diffusion",
                       out=str(ckpt / SUITE / "dp"), config=TINY_POLICY, steps=3, batch_size=8)
    checkpoints = ckpt
    shipped = tmp_path / "shipped.toml"
    write_guidance_profile(shipped, {"fp": {"eta": 0.7}, "dp": {"eta": 0.3}}, ["the earlier calibration"])
    out = tmp_path / "ddpm"
    args = calibrate_args(out, checkpoints, "--dp-sampler", "ddpm", "--update-profile", str(shipped))
    args[args.index("--policies") + 1] = "dp"
    assert main(args) == 0
    own = read_guidance_profile(str(out / "profile.toml"))
    assert set(own) == {"dp_ddpm"}
    parts = [p for p in (out / "parts").iterdir() if not p.name.startswith("nopg")]
    man = json.loads((parts[0] / "manifest.json").read_text())
    assert man["config"]["dp_sampler"] == "ddpm"  # the parts sampled by DDPM
    merged = read_guidance_profile(str(shipped))
    assert merged["fp"] == {"eta": 0.7} and merged["dp"] == {"eta": 0.3} and merged["dp_ddpm"] == own["dp_ddpm"]
    text = shipped.read_text()
    assert text.startswith("# the earlier calibration\n") and "--dp-sampler ddpm" in text
    # `run` picks each kind's table: DDPM -> dp_ddpm, DDIM -> dp.
    def eta(sampler, profile=shipped):
        cfg = load("quick", suites=(SUITE,), policies=("dp",), arms=("nopg", "pg"), dp_sampler=sampler, guidance_profile=str(profile))
        return cfg.guidance_for("dp").eta
    assert eta("ddpm") == own["dp_ddpm"]["eta"] and eta("ddim") == 0.3
    # A profile without a dp_ddpm table: DDPM falls back to dp's settings.
    only_dp = tmp_path / "only_dp.toml"
    write_guidance_profile(only_dp, {"dp": {"eta": 0.3}})
    assert eta("ddpm", only_dp) == 0.3


def test_a_bad_profile_to_update_exits_2_before_anything_runs(checkpoints, tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("eta = 1\n")
    out = tmp_path / "never"
    assert main(calibrate_args(out, checkpoints, "--update-profile", str(bad))) == 2
    assert "expected only [guidance.POLICY] tables" in capsys.readouterr().err and not out.exists()
    assert bad.read_text() == "eta = 1\n"
