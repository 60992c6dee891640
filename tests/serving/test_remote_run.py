"""`run` with a served policy: a real libero_goal episode per arm (nopg / pg, paired)
with a random-init tiny LeRobot DP served from the policy environment, guided by the
conftest's tiny PANet; a server killed mid-episode gives that episode an error record,
and --resume runs it again against a restarted server."""

import json

import pytest
import policy_env
from conftest import SUITE
from policy_env import VISION_SIZE, tiny_lerobot, tiny_vision  # noqa: F401  (fixtures)

from prigo_harness.run.records import RECORDS, read_records
from prigo_harness.run.runner import main
from prigo_harness.errors import ServerError
from prigo_harness.serving.client import RemotePolicy

pytestmark = pytest.mark.skipif(not policy_env.available(), reason=policy_env.SKIP_REASON)


def args(out, ckpt, url, *extra):
    return ["--suites", SUITE, "--tasks", "0", "--episodes", "1", "--policies", f"lerobot={url}", "--step-budget", "24",
            "--workers", "1", "--out", str(out), "--checkpoints", str(ckpt), "--no-progress", *extra]


def test_a_served_policy_runs_paired_arms_and_survives_a_dead_server(tiny_lerobot, checkpoints, tmp_path, monkeypatch):  # noqa: F811
    out = tmp_path / "run"
    with policy_env.serve("--lerobot", str(tiny_lerobot)) as (proc, url):
        real = RemotePolicy.sample_chunk
        calls = {"n": 0}

        def killed_on_the_pg_arms_second_chunk(self, *a, **kw):
            calls["n"] += 1
            if calls["n"] == 5:  # nopg took chunks 1-3 (24 steps, 8 per chunk); pg dies at its 2nd
                proc.kill()
                proc.wait(10)
            return real(self, *a, **kw)

        monkeypatch.setattr(RemotePolicy, "sample_chunk", killed_on_the_pg_arms_second_chunk)
        assert main(args(out, checkpoints, url)) == 0
        monkeypatch.setattr(RemotePolicy, "sample_chunk", real)
    recs = {r["arm"]: r for r in read_records(out / RECORDS)}
    assert recs["nopg"]["steps"] == 24 and recs["nopg"]["chunks"] == 3 and "error" not in recs["nopg"]
    err = recs["pg"]["error"]
    assert err["type"] == "ServerError" and "closed the connection during a chunk request" in err["message"]
    man = json.loads((out / "manifest.json").read_text())
    ident = man["checkpoints"][f"{SUITE}/lerobot"]["identity"]
    assert ident["policy"] == "lerobot/diffusion" and ident["versions"]["torch"] == "2.10.0"
    assert man["config"]["servers"] == [f"lerobot={url}"]

    # A restarted server (another port, same checkpoint): --resume runs only the failed episode.
    with policy_env.serve("--lerobot", str(tiny_lerobot)) as (_, url2):
        assert main(args(out, checkpoints, url2, "--resume")) == 0
    recs = read_records(out / RECORDS)
    assert sorted(r["arm"] for r in recs) == ["nopg", "pg"] and not any("error" in r for r in recs)
    pg = next(r for r in recs if r["arm"] == "pg")
    assert pg["steps"] == 24 and pg["loss_after"] < pg["loss_before"]


def test_an_unreachable_server_exits_2_before_anything_is_written(checkpoints, tmp_path, capsys):
    out = tmp_path / "none"
    assert main(args(out, checkpoints, "ws://127.0.0.1:9")) == 2
    assert "cannot be reached" in capsys.readouterr().err and not out.exists()


def test_run_starts_and_stops_a_local_server_itself(tiny_lerobot, checkpoints, tmp_path):  # noqa: F811
    out = tmp_path / "one"
    assert main(args(out, checkpoints, f"lerobot-server:{tiny_lerobot}", "--arms", "nopg")) == 0
    (rec,) = read_records(out / RECORDS)
    assert rec["steps"] == 24 and "error" not in rec
    man = json.loads((out / "manifest.json").read_text())
    (entry,) = man["config"]["servers"]
    url = entry.partition("=")[2]
    assert url.startswith("ws://127.0.0.1:") and man["checkpoints"][f"{SUITE}/lerobot"]["identity"]["checkpoint"] == str(tiny_lerobot)
    with pytest.raises(ServerError, match="cannot be reached"):  # stopped with the run
        RemotePolicy(url)


def test_a_served_vision_policy_sees_the_cameras_and_mismatches_are_error_records(tiny_vision, tiny_lerobot, checkpoints, tmp_path):  # noqa: F811
    size = str(VISION_SIZE)
    out = tmp_path / "vision"
    assert main(args(out, checkpoints, f"lerobot-server:{tiny_vision}", "--arms", "nopg,pg", "--cameras", "agentview,wrist",
                     "--image-size", size)) == 0
    recs = read_records(out / RECORDS)
    assert len(recs) == 2 and not any("error" in r for r in recs) and all(r["steps"] == 24 for r in recs)
    man = json.loads((out / "manifest.json").read_text())
    assert man["protocol"]["observation"]["image_size"] == VISION_SIZE
    # A vision policy without the cameras, or at another size; images for a state policy.
    for i, (server, extra, says) in enumerate([(tiny_vision, [], "run with --cameras agentview,wrist"),
                                (tiny_vision, ["--cameras", "agentview,wrist", "--image-size", "48"], f"--image-size {size}"),
                                (tiny_lerobot, ["--cameras", "agentview"], "takes no images")]):
        bad = tmp_path / f"bad{i}"
        main(args(bad, checkpoints, f"lerobot-server:{server}", "--arms", "nopg", *extra))
        (rec,) = read_records(bad / RECORDS)
        assert rec["error"]["type"] == "ConfigError" and says in rec["error"]["message"], rec["error"]
