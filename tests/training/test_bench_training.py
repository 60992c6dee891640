"""The training-throughput benchmark (``bench-training``): a tiny run writes both sides,
the parameter counts and the native / torch ratio (skipped without ``.venv-policy``)."""

import re

import pytest

import policy_env
from prigo_harness.bench import training as bench_training


def test_the_benchmark_reports_both_sides_and_their_ratio(tmp_path):
    if not policy_env.available():
        pytest.skip(policy_env.SKIP_REASON)
    out = tmp_path / "training.md"
    assert bench_training.main(["--steps", "6", "--rounds", "1", "--kinds", "flow", "--out", str(out)]) == 0
    text = out.read_text()
    rows = [r.split(" | ") for r in text.splitlines() if r.startswith(("| native |", "| torch |"))]
    assert sorted((r[0], r[1], r[2]) for r in rows) == [("| native", "FP", "1"), ("| native", "FP", "2"),
                                                       ("| torch", "DP", "1"), ("| torch", "DP", "2")]
    assert all(float(r[3]) > 0 for r in rows)
    ratios = [float(r.split(" | ")[-1].rstrip(" |")) for r in text.splitlines() if r.startswith("| FP |")]
    assert len(ratios) == 2 and all(x > 0 for x in ratios)
    assert "native / torch" in text and "no flow-matching policy" in text
    native, torch = (int(n.replace(",", "")) for n in re.findall(r"(?:FP|torch DP) ([\d,]+)", text)[:2])
    assert abs(torch - native) / native < 0.1  # the torch U-Net is sized to the native one


def test_a_missing_policy_environment_is_a_clear_error(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(bench_training, "POLICY_PYTHON", tmp_path / "none" / "python")
    assert bench_training.main(["--steps", "1", "--rounds", "1", "--out", str(tmp_path / "t.md")]) == 2
    assert "policy environment" in capsys.readouterr().err and not (tmp_path / "t.md").exists()
