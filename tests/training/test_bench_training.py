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
    rows = [r.split(" | ") for r in text.splitlines() if r.startswith(("| native, ", "| torch |"))]
    assert sorted((r[0], r[1], r[2]) for r in rows) == [
        ("| native, AVX-512 kernel", "FP", "1"), ("| native, AVX-512 kernel", "FP", "2"),
        ("| native, gemm's AVX2", "FP", "1"), ("| native, gemm's AVX2", "FP", "2"),
        ("| torch", "DP", "1"), ("| torch", "DP", "2")]
    assert all(float(r[3]) > 0 for r in rows)
    # per thread count and native route: the medians', best rounds' and per-round ratios to torch
    to_torch = [r.strip("| ").split(" | ") for r in text.splitlines() if r.startswith("| FP |") and "torch" not in r and len(r.split(" | ")) == 6]
    assert sorted((r[1], r[2]) for r in to_torch) == [("1", "AVX-512 kernel"), ("1", "gemm's AVX2"), ("2", "AVX-512 kernel"), ("2", "gemm's AVX2")]
    rate = {(r[0].split(", ")[-1].strip("| "), r[2]): float(r[3]) for r in rows}  # (route or torch, threads) -> samples/s
    for _, threads, route, by_medians, by_best, by_rounds in to_torch:
        # one round: every figure is that round's, so the three ratios agree
        # (the rates are printed to 0.1 samples/s: their ratio is known only that well, which
        # on a loaded machine, torch slow and the ratio near 9, is more than 0.01)
        native_rate, torch_rate = rate[(route, threads)], rate[("torch", threads)]
        want = native_rate / torch_rate
        tol = want * (0.05 / native_rate + 0.05 / torch_rate) + 0.005
        assert float(by_medians) == pytest.approx(want, abs=tol)
        assert float(by_medians) == float(by_best) == pytest.approx(float(by_rounds), abs=0.01)
    kernels = [r.strip("| ").split(" | ") for r in text.splitlines() if r.startswith("| FP |") and len(r.split(" | ")) == 5]
    assert len(kernels) == 2 and all(float(x) > 0 for r in kernels for x in r[2:])
    assert "native / torch" in text and "no flow-matching policy" in text
    native, torch = (int(n.replace(",", "")) for n in re.findall(r"(?:FP|torch DP) ([\d,]+)", text)[:2])
    assert abs(torch - native) / native < 0.1  # the torch U-Net is sized to the native one


def test_a_missing_policy_environment_is_a_clear_error(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(bench_training, "POLICY_PYTHON", tmp_path / "none" / "python")
    assert bench_training.main(["--steps", "1", "--rounds", "1", "--out", str(tmp_path / "t.md")]) == 2
    assert "policy environment" in capsys.readouterr().err and not (tmp_path / "t.md").exists()
