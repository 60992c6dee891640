"""--last-down-dims NAME=W1,W2,W3: one more training of a policy after its last round, on
that round's data at wider UNet widths, competing with its rounds on the selection states."""

import contextlib
import io
import json

import pytest

from prigo_harness.errors import ConfigError
from prigo_harness.policies.checkpoints import load_policy, meta
from prigo_harness.training import demos
from prigo_harness.training.build_reference import main, parse_args


@pytest.mark.parametrize("bad", [["dp=40,81,160"], ["dp=a,b"], ["dp="], ["fp=0,8"], ["40,80,160"], ["pi0=40,80,160"],
                                 ["dp=40,80,160", "dp=48,96,192"]])
def test_settings_that_the_unet_or_the_build_cannot_take_are_refused_by_name(bad):
    with pytest.raises(ConfigError, match="--last-down-dims"):
        parse_args([x for item in bad for x in ("--last-down-dims", item)])


def test_widths_parse_to_tuples_per_policy():
    a = parse_args(["--last-down-dims", "dp=40,80,160", "--last-down-dims", "fp=48,96,192"])
    assert a.last_down_dims == {"dp": (40, 80, 160), "fp": (48, 96, 192)}
    assert parse_args([]).last_down_dims == {}


def test_a_recorded_recipe_of_either_spelling_reads_back():
    from prigo_harness.training.policy_build import Recipe

    base = {"episodes": 1, "steps": 2, "snapshot_every": 1}
    assert Recipe.from_record({**base, "dp_last_down_dims": [40, 80, 160]}).last_down_dims == {"dp": (40, 80, 160)}
    assert Recipe.from_record({**base, "last_down_dims": {"fp": [48, 96, 192]}}).last_down_dims == {"fp": (48, 96, 192)}
    assert Recipe.from_record(base).last_down_dims == {}


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """Three scripted demos of one libero_goal task."""
    d = tmp_path_factory.mktemp("demos")
    assert demos.main(["--suite", "libero_goal", "--tasks", "press_the_button", "--episodes", "3",
                       "--out", str(d), "--no-progress"]) == 0
    return d


def test_a_training_at_other_widths_is_not_reused(recorded, tmp_path):
    from prigo_harness.training.policy_build import Recipe, _train

    r = Recipe(episodes=3, steps=2, snapshot_every=0, actions_from="executed")
    d, out = str(recorded / "libero_goal.hdf5"), str(tmp_path / "dp")
    first = _train("libero_goal", "diffusion", d, [], out, r, False, (8, 16, 32))
    assert meta(load_policy(tmp_path / "dp.json"))["config"]["unet"]["down_dims"] == [8, 16, 32]
    assert _train("libero_goal", "diffusion", d, [], out, r, False, (8, 16, 32))["seconds"] == first["seconds"]
    _train("libero_goal", "diffusion", d, [], out, r, False, (16, 32, 64))
    assert meta(load_policy(tmp_path / "dp.json"))["config"]["unet"]["down_dims"] == [16, 32, 64]


def test_each_wide_policy_competes_with_its_rounds(recorded, tmp_path):
    with contextlib.redirect_stdout(io.StringIO()):
        status = main(["--suites", "libero_goal", "--skip-demos", "--demos", str(recorded), "--episodes", "3",
                       "--policy-steps", "2", "--snapshot-every", "1", "--select-states", "1", "--eval-states", "0",
                       "--dagger-rounds", "0", "--last-down-dims", "dp=8,16,32", "--last-down-dims", "fp=16,32,64", "--panet-steps", "1",
                       "--panet-dagger-episodes", "0", "--out", str(tmp_path / "ck"), "--work", str(tmp_path / "work"),
                       "--results", str(tmp_path / "res"), "--no-progress"])
    assert status == 0
    curve = json.loads((tmp_path / "res" / "training" / "reference" / "libero_goal" / "selection.json").read_text())
    assert sorted(curve) == ["dp_r0", "dp_r0_wide", "fp_r0", "fp_r0_wide"]
    row = [r for r in json.loads((tmp_path / "res" / "reference.json").read_text()) if r["suite"] == "libero_goal"][0]
    for name, widths in (("dp", [8, 16, 32]), ("fp", [16, 32, 64])):
        wide = meta(load_policy(tmp_path / "work" / "libero_goal" / f"{name}_r0_wide.json"))
        assert wide["config"]["unet"]["down_dims"] == widths
        installed = meta(load_policy(tmp_path / "ck" / "libero_goal" / f"{name}.json"))
        sel = installed["info"]["selection"]
        assert sel["round"] == 0 and sel["recipe"]["last_down_dims"] == {"dp": [8, 16, 32], "fp": [16, 32, 64]}
        # the installed policy is the wide one exactly when its selection says so
        narrow = meta(load_policy(tmp_path / "work" / "libero_goal" / f"{name}_r0.json"))["config"]["unet"]["down_dims"]
        assert installed["config"]["unet"]["down_dims"] == sel.get("down_dims", narrow)
        assert [rd.get("down_dims") for rd in row[name]["rounds"]] == [None, widths]


def test_round_seeds_below_zero_are_refused():
    with pytest.raises(ConfigError, match="--round-seeds"):
        parse_args(["--round-seeds", "-1"])


def test_rounds_compared_on_fresh_seeds(recorded, tmp_path):
    """--round-seeds: every round's selected snapshot is rolled out again at fresh seeds of
    the selection states, and the installed selection records that score beside its own."""
    from prigo_harness.training.curves import read_rows
    from prigo_harness.training.policy_build import FRESH_SEED_STRIDE

    argv = ["--suites", "libero_goal", "--skip-demos", "--demos", str(recorded), "--episodes", "3",
            "--policy-steps", "2", "--snapshot-every", "1", "--select-states", "1", "--eval-states", "0",
            "--dagger-rounds", "1", "--dagger-episodes", "1", "--dagger-below", "1", "--round-seeds", "2",
            "--panet-steps", "1", "--panet-dagger-episodes", "0", "--out", str(tmp_path / "ck"),
            "--work", str(tmp_path / "work"), "--results", str(tmp_path / "res"), "--no-progress"]
    with contextlib.redirect_stdout(io.StringIO()):
        assert main(argv) == 0
    row = [r for r in json.loads((tmp_path / "res" / "reference.json").read_text()) if r["suite"] == "libero_goal"][0]
    cache = tmp_path / "work" / "libero_goal" / "curves" / "fresh.csv"
    kept = read_rows(cache)
    assert len(kept) == 2 * 2 * 2  # two policies, two rounds, two seeds
    # started again, the build rolls out nothing it has scored (the file does not grow) and chooses alike
    with contextlib.redirect_stdout(io.StringIO()):
        assert main([*argv, "--reuse"]) == 0
    assert read_rows(cache) == kept
    again = [r for r in json.loads((tmp_path / "res" / "reference.json").read_text()) if r["suite"] == "libero_goal"][0]
    assert [[rd["selection"] for rd in again[n]["rounds"]] for n in ("dp", "fp")] == [[rd["selection"] for rd in row[n]["rounds"]] for n in ("dp", "fp")]
    for name in ("dp", "fp"):
        fresh = [rd["selection"]["fresh"] for rd in row[name]["rounds"]]
        assert len(fresh) == 2  # rounds 0 and 1
        for f in fresh:
            assert f["seeds"] == [FRESH_SEED_STRIDE, 2 * FRESH_SEED_STRIDE] and f["n"] == 2  # one task, one state, two seeds
            assert 0 <= f["wins"] <= f["n"] and f["success"] == f["wins"] / f["n"]
        sel = meta(load_policy(tmp_path / "ck" / "libero_goal" / f"{name}.json"))["info"]["selection"]
        # the installed round is the best at the fresh seeds (ties: the earlier round)
        scores = [f["success"] for f in fresh]
        assert sel["round"] == scores.index(max(scores)) and sel["fresh"] == fresh[sel["round"]]
