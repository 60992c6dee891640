"""Paired videos, replay and the HTML report, on a tiny real run (the shipped libero_goal
FP policy and PANet, one episode per arm, nopg + pg + oracle, 40 steps).

The browser test loads the report in Debian's headless Chromium (scripts/setup.sh
installs it where apt-get runs as root; CI does) and keeps a screenshot in
target/test-artifacts/report.png.
"""

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import measured
from prigo_harness.report.html import write_trend_page
from prigo_harness.report.pair_video import HOLD
from prigo_harness.errors import RecordsError
from prigo_harness.run.records import RECORDS, read_records
from prigo_harness.run.runner import main

from chromium_cdp import Chromium, find_chromium

ROOT = Path(__file__).resolve().parents[2]
ARTIFACTS = ROOT / "target" / "test-artifacts"
ARGS = ["--suites", "libero_goal", "--tasks", "1", "--episodes", "1", "--policies", "fp", "--arms", "nopg,pg,oracle",
        "--step-budget", "40", "--workers", "1", "--executor", "serial", "--no-progress"]


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """The same tiny run without and with --video 1."""
    root = tmp_path_factory.mktemp("report")
    assert main([*ARGS, "--out", str(root / "plain")]) == 0
    assert main([*ARGS, "--out", str(root / "video"), "--video", "1"]) == 0
    return root / "plain", root / "video"


def test_video_does_not_change_the_records_and_replays_reproduce_them(runs):
    plain, video = runs
    assert measured(read_records(plain / RECORDS)) == measured(read_records(video / RECORDS))
    assert not (plain / "report" / "videos").exists()  # no --video: nothing rendered
    index = json.loads((video / "report" / "videos.json").read_text())
    assert sorted(Path(e["video"]).name for e in index) == [
        "libero_goal-t1-i0-s0-fp-oracle-full--vs-nopg.mp4", "libero_goal-t1-i0-s0-fp-pg-full--vs-nopg.mp4"]
    for e in index:
        assert e["mismatch"] == {}, e  # the replayed records equal the recorded ones, timings aside
        assert e["frames"] == 40 + 1 + HOLD and e["steps"] == 80


def test_video_file_decodes_to_the_pair_layout(runs):
    import imageio_ffmpeg

    path = runs[1] / "report" / "videos" / "libero_goal-t1-i0-s0-fp-pg-full--vs-nopg.mp4"
    reader = imageio_ffmpeg.read_frames(str(path))
    meta = next(reader)
    frames = [np.frombuffer(f, np.uint8) for f in reader]
    assert meta["size"] == (512, 352) and meta["fps"] == 20 and len(frames) == 40 + 1 + HOLD
    last = frames[-1].reshape(352, 512, 3)
    # both arms failed within 40 steps: each panel is framed in red at the end
    assert last[22, 2, 0] > 150 and last[22, 2, 1] < 90 and last[22, 258, 0] > 150


def test_no_renderer_without_video(runs):
    from prigo_harness.report.replay import load_run
    from prigo_harness.run.worker import Worker

    cfg, ckpt, records = load_run(runs[0])
    worker = Worker(cfg, ckpt)
    key = sorted(records)[0]
    rec = worker.run(key)
    env = next(iter(worker._envs.values()))
    assert env.unwrapped.sim_env.sim._render_context_offscreen is None
    assert measured([rec]) == measured([records[key]])  # a fresh worker: the recorded episode again
    worker.close()


def test_load_run_reads_gzipped_records(runs, tmp_path):
    """A run shipped as results/ ships large ones (records.jsonl.gz) loads the same records."""
    import gzip
    import shutil

    from prigo_harness.report.replay import load_run

    run = tmp_path / "packed"
    shutil.copytree(runs[0], run, ignore=shutil.ignore_patterns("report"))
    plain = load_run(runs[0])[2]
    (run / "records.jsonl.gz").write_bytes(gzip.compress((run / "records.jsonl").read_bytes()))
    (run / "records.jsonl").unlink()
    assert load_run(run)[2] == plain and plain
    (run / "records.jsonl.gz").unlink()
    with pytest.raises(RecordsError, match="neither records.jsonl"):
        load_run(run)


def test_replay_one_episode_and_refusals(runs, tmp_path):
    import shutil

    run = tmp_path / "plain"
    shutil.copytree(runs[0], run)  # the plain run stays without videos for the other tests
    cmd = [sys.executable, "-m", "prigo_harness", "replay", str(run)]
    ok = subprocess.run([*cmd, "--episode", "libero_goal-t1-i0-s0-fp-pg-full", "--single"], capture_output=True, text=True, cwd=ROOT)
    assert ok.returncode == 0, ok.stderr
    assert (run / "report" / "videos" / "libero_goal-t1-i0-s0-fp-pg-full.mp4").exists()
    assert "libero_goal-t1-i0-s0-fp-pg-full.mp4" in (run / "report" / "index.html").read_text()
    for bad, message in (("libero_goal-t1-i3-s0-fp-pg-full", "no record of episode"), ("nonsense", "not an episode key")):
        r = subprocess.run([*cmd, "--episode", bad], capture_output=True, text=True, cwd=ROOT)
        assert r.returncode == 2 and message in r.stderr, r.stderr


def test_report_page_is_static_and_its_links_resolve(runs):
    page = runs[1] / "report" / "index.html"
    text = page.read_text()
    assert not re.search(r"(src|href)=\"(https?:)?//", text) and "<script" not in text
    for target in re.findall(r'(?:src|href)="([^"#]+)"', text):
        assert (page.parent / target).exists(), target
    assert "Success rate, % [95% Wilson interval]" in text and "McNemar p pg vs nopg [Holm] (pairs: won / lost)" in text
    assert 'class="won">0</td><td class="lost">0</td><td class="tied">1</td>' in text
    assert "config_hash" not in text or "Config" in text
    assert json.loads((runs[1] / "manifest.json").read_text())["versions"]["mujoco"] in text


def test_trend_folder_gets_an_index(tmp_path):
    import shutil

    root = tmp_path / "nightly"
    shutil.copytree(ROOT / "results" / "nightly", root)
    shutil.rmtree(root / "2026-12-13-seed1" / "report")
    text = write_trend_page(root).read_text()
    assert "<h1>Nightly trend</h1>" in text and 'src="trend.png"' in text and "<table>" in text
    assert '<a href="2026-12-13-seed0/report/index.html">' in text and "2026-12-13-seed1 (no report)" in text


def test_report_in_headless_chromium(runs):
    exe = find_chromium()
    if exe is None:
        if os.environ.get("CI"):
            pytest.fail("CI must run the browser test: scripts/setup.sh installs Debian's chromium")
        pytest.skip("no chromium (scripts/setup.sh installs it where apt-get runs as root)")
    browser = Chromium(exe)
    try:
        browser.load((runs[1] / "report" / "index.html").as_uri())
        videos = browser.evaluate("""new Promise(done => {
            const vs = [...document.querySelectorAll('video')], t0 = Date.now();
            const poll = () => (vs.every(v => v.readyState >= 1 || v.error) || Date.now() - t0 > 20000)
                ? done(vs.map(v => ({ready: v.readyState, error: v.error && v.error.code, width: v.videoWidth})))
                : setTimeout(poll, 100);
            poll(); })""")
        page = browser.evaluate("""({tables: document.querySelectorAll('table').length,
            titles: [...document.querySelectorAll('h3')].map(h => h.textContent),
            images: [...document.images].map(i => i.complete && i.naturalWidth > 0)})""")
        browser.evaluate("document.getElementById('pairs').scrollIntoView()")
        browser.screenshot(ARTIFACTS / "report.png")
        errors = browser.errors()
    finally:
        browser.close()
    assert len(videos) == 2 and all(v["error"] is None and v["ready"] >= 1 and v["width"] == 512 for v in videos), videos
    assert page["tables"] >= 6 and any(t.startswith("Success rate") for t in page["titles"]), page
    assert page["images"] and all(page["images"]), page
    assert errors == []
    assert (ARTIFACTS / "report.png").stat().st_size > 10_000
