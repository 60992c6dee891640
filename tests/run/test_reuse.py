"""`run --reuse RUN`: episodes another run recorded under what reaches their arm are taken,
not rerun, and the run's records equal a fresh run's; nothing else is taken, and a folder
that cannot stand in exits 2 before anything is written."""

import json

from conftest import measured, run_args

from prigo_harness.run.records import RECORDS, read_records
from prigo_harness.run.reuse import arm_fingerprint
from prigo_harness.run.runner import main


def by_arm(records):
    out = {}
    for r in records:
        out.setdefault(r["arm"], []).append(r)
    return out


def test_added_arms_reuse_the_recorded_ones_and_equal_a_fresh_run(serial_run, checkpoints, tmp_path, capsys):
    # serial_run: fp, arms nopg + pg, 2 tasks x init state 0. Add the oracle arm.
    args = lambda out, *x: run_args(out, checkpoints, "--workers", "1", "--arms", "nopg,pg,oracle", *x)  # noqa: E731
    assert main(args(tmp_path / "reused", "--reuse", str(serial_run))) == 0
    assert "reuse: 4 episode(s) from" in capsys.readouterr().err
    assert main(args(tmp_path / "fresh")) == 0
    reused, fresh = read_records(tmp_path / "reused" / RECORDS), read_records(tmp_path / "fresh" / RECORDS)
    assert len(reused) == 6 and measured(reused) == measured(fresh)
    # The reused records are the other run's own, timings included; the manifest says so.
    old = {json.dumps(r, sort_keys=True) for r in read_records(serial_run / RECORDS)}
    assert sum(json.dumps(r, sort_keys=True) in old for r in reused) == 4
    man = json.loads((tmp_path / "reused" / "manifest.json").read_text())
    assert [(e["run"], e["episodes"]) for e in man["reused_from"]] == [(str(serial_run), 4)]
    assert man["config_hash"] == json.loads((tmp_path / "fresh" / "manifest.json").read_text())["config_hash"]
    # The tables say which records came from elsewhere (their timings were measured there).
    assert "## Reused records\n\n4 records were taken" in (tmp_path / "reused" / "tables" / "tables.md").read_text()
    assert "Reused records" not in (tmp_path / "fresh" / "tables" / "tables.md").read_text()
    # A resume with --reuse again takes nothing more and runs nothing.
    assert main(args(tmp_path / "reused", "--reuse", str(serial_run), "--resume")) == 0
    assert len(read_records(tmp_path / "reused" / RECORDS)) == 6


def test_other_guidance_reuses_only_the_unguided_arm(serial_run, checkpoints, tmp_path, capsys):
    out = tmp_path / "eta"
    assert main(run_args(out, checkpoints, "--workers", "1", "--guidance", "eta=3.0", "--guidance", "step_rule=raw",
                         "--reuse", str(serial_run))) == 0
    assert "reuse: 2 episode(s)" in capsys.readouterr().err
    mine, theirs = by_arm(read_records(out / RECORDS)), by_arm(read_records(serial_run / RECORDS))
    assert measured(mine["nopg"]) == measured(theirs["nopg"])
    assert measured(mine["pg"]) != measured(theirs["pg"])  # rerun under the new settings


def test_a_folder_that_cannot_stand_in_exits_2_and_writes_nothing(serial_run, checkpoints, tmp_path, capsys):
    for bad, message in [(tmp_path / "nothing", "no manifest.json"), (serial_run, "checkpoint folder differs")]:
        out = tmp_path / "out"
        extra = ["--checkpoints", str(tmp_path / "elsewhere")] if bad == serial_run else []
        if extra:
            import shutil

            shutil.copytree(checkpoints, tmp_path / "elsewhere", dirs_exist_ok=True)
        args = run_args(out, checkpoints, "--workers", "1", "--reuse", str(bad))
        if extra:
            args[args.index("--checkpoints") + 1] = extra[1]
        assert main(args) == 2
        assert message in capsys.readouterr().err and not out.exists()


def test_fingerprints_ignore_coverage_and_what_an_arm_never_reads():
    base = {"suites": ["libero_goal"], "arms": ["nopg", "pg"], "guidance": {"eta": 2.0}, "oracle_flip": 0.0, "variant": "shifted"}
    wider = {**base, "suites": ["libero_goal", "libero_object"], "arms": ["nopg", "pg", "oracle"], "ablation": True}
    assert all(arm_fingerprint(base, "fp", a) == arm_fingerprint(wider, "fp", a) for a in ("nopg", "pg", "oracle"))
    other_eta = {**base, "guidance": {"eta": 1.0}}
    assert arm_fingerprint(base, "fp", "nopg") == arm_fingerprint(other_eta, "fp", "nopg")
    assert arm_fingerprint(base, "fp", "pg") != arm_fingerprint(other_eta, "fp", "pg")
    # A policy's own settings are what its guided arm reads, however they were given.
    own = {**other_eta, "policy_guidance": [{"policy": "fp", "guidance": {"eta": 2.0}}]}
    assert arm_fingerprint(base, "fp", "pg") == arm_fingerprint(own, "fp", "pg")
    assert arm_fingerprint(base, "fp", "nopg") != arm_fingerprint({**base, "variant": "nominal"}, "fp", "nopg")


def test_a_checkpoint_rebuilt_in_place_is_not_the_recorded_one(serial_run, checkpoints, tmp_path, capsys):
    """The manifest names each local checkpoint's digest: records of a checkpoint since
    rebuilt in the same folder are neither reused nor resumed, and a pre-digest manifest
    cannot stand in for a run that names them."""
    import shutil

    from prigo_harness.policies.checkpoints import digest

    root = tmp_path / "ckpt"
    shutil.copytree(checkpoints, root)
    assert main(run_args(tmp_path / "first", root, "--workers", "1")) == 0
    man = json.loads((tmp_path / "first" / "manifest.json").read_text())
    assert man["checkpoints"]["libero_goal/fp"]["digest"] == digest("libero_goal", "fp", root=root)
    assert man["checkpoints"]["libero_goal/panet_full"]["digest"] == digest("libero_goal", "panet_full", root=root)
    # Rebuilt: the same architecture and shapes, other bytes.
    meta = json.loads((root / "libero_goal" / "fp.json").read_text())
    meta["info"] = {**(meta.get("info") or {}), "rebuilt": True}
    (root / "libero_goal" / "fp.json").write_text(json.dumps(meta))
    capsys.readouterr()
    # --reuse runs the cells that read it again (here all: every arm reads fp) and says why.
    assert main(run_args(tmp_path / "second", root, "--workers", "1", "--reuse", str(tmp_path / "first"))) == 0
    err = capsys.readouterr().err
    assert "reuse: 0 episode(s)" in err and "4 record(s) of" in err and "libero_goal/fp: digest \"sha256:" in err
    assert "reused_from" not in json.loads((tmp_path / "second" / "manifest.json").read_text())
    assert main(run_args(tmp_path / "first", root, "--workers", "1", "--resume")) == 2
    assert "libero_goal/fp is not the one this run started with" in capsys.readouterr().err
    # A manifest of before the digests: its records cannot be matched to a checkpoint.
    old = tmp_path / "old"
    shutil.copytree(serial_run, old)
    m = json.loads((old / "manifest.json").read_text())
    for entry in m["checkpoints"].values():
        entry.pop("digest", None)
    (old / "manifest.json").write_text(json.dumps(m))
    assert main(run_args(tmp_path / "third", checkpoints, "--workers", "1", "--reuse", str(old))) == 0
    err = capsys.readouterr().err
    assert "reuse: 0 episode(s)" in err and "predates them" in err


def test_only_the_cells_of_a_changed_checkpoint_run_again():
    from prigo_harness.run.episodes import EpisodeKey
    from prigo_harness.run.reuse import changed_checkpoints, reads

    nopg = EpisodeKey("libero_long", 0, 0, 0, "fp", "nopg", "full", None)
    pg = EpisodeKey("libero_long", 0, 0, 0, "fp", "pg", "no_hybrid", None)
    assert reads(nopg) == ("libero_long/fp",) and reads(pg) == ("libero_long/fp", "libero_long/panet_no_hybrid")
    mine = {"checkpoints": {"a/fp": {"digest": "x"}, "a/dp": {"digest": "y"}, "b/fp": {"digest": "z"}}}
    theirs = {"checkpoints": {"a/fp": {"digest": "x"}, "a/dp": {"digest": "w"}, "b/fp": {}}}
    changed = changed_checkpoints(mine, theirs)
    assert sorted(changed) == ["a/dp", "b/fp"]
    # Only what differs, there -> here; a manifest before digests says so.
    assert changed["a/dp"] == 'digest "w" -> "y"' and "predates" in changed["b/fp"]
    mine["checkpoints"]["a/dp"]["horizon"] = 16
    assert changed_checkpoints(mine, theirs)["a/dp"] == 'digest "w" -> "y", horizon null -> 16'
