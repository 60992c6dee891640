"""The core's statistics through the bindings, against exact-integer (or, for Welch,
`math.erfc`) references on many random inputs."""

import math
import random

import pytest

from prigo_harness import _core, errors


# ------------------------------------------------------------------ references
def mcnemar_ref(b: int, c: int) -> float:
    n = b + c
    if n == 0:
        return 1.0
    return min(1.0, 2 * sum(math.comb(n, i) for i in range(min(b, c) + 1)) / 2**n)


def fisher_ref(k1: int, n1: int, k2: int, n2: int) -> float:
    big_n, k = n1 + n2, k1 + k2
    if big_n == 0:
        return 1.0

    def weight(x: int) -> int:
        return math.comb(k, x) * math.comb(big_n - k, n1 - x)

    obs = weight(k1)
    support = range(max(0, n1 + k - big_n), min(n1, k) + 1)
    tail = sum(w for w in map(weight, support) if w * 10**7 <= obs * (10**7 + 1))
    return min(1.0, tail / math.comb(big_n, n1))


def welch_ref(a, b) -> float:
    if len(a) < 2 or len(b) < 2:
        return 1.0
    ma, mb = sum(a) / len(a), sum(b) / len(b)
    va = sum((x - ma) ** 2 for x in a) / (len(a) - 1)
    vb = sum((x - mb) ** 2 for x in b) / (len(b) - 1)
    se = math.sqrt(va / len(a) + vb / len(b))
    if se == 0:
        return 1.0 if ma == mb else 0.0
    return math.erfc(abs(ma - mb) / se / math.sqrt(2))


# ------------------------------------------------------------------ tests
def test_mcnemar_matches_the_exact_binomial():
    rng = random.Random(0)
    cases = [(0, 0), (1, 6), (6, 1), (5, 5), (0, 10), (0, 1074), (3000, 2900)]
    cases += [(rng.randrange(200), rng.randrange(200)) for _ in range(300)]
    for b, c in cases:
        assert _core.mcnemar_exact(b, c) == pytest.approx(mcnemar_ref(b, c), rel=1e-9, abs=1e-300), (b, c)


def test_fisher_matches_the_exact_hypergeometric():
    rng = random.Random(1)
    cases = [(9, 10, 2, 10), (0, 0, 0, 0), (0, 5, 5, 5), (1, 2, 1, 2), (3, 7, 5, 7), (0, 1, 0, 0)]
    for _ in range(400):
        n1, n2 = rng.randrange(0, 80), rng.randrange(0, 80)
        cases.append((rng.randint(0, n1), n1, rng.randint(0, n2), n2))
    for _ in range(20):
        n1, n2 = rng.randrange(500, 3000), rng.randrange(500, 3000)
        cases.append((rng.randint(0, n1), n1, rng.randint(0, n2), n2))
    for k1, n1, k2, n2 in cases:
        want = fisher_ref(k1, n1, k2, n2)
        assert _core.fisher_exact(k1, n1, k2, n2) == pytest.approx(want, rel=1e-9, abs=1e-300), (k1, n1, k2, n2)
    assert _core.fisher_exact(9, 10, 2, 10) == pytest.approx(0.005477494641581328, abs=1e-12)
    assert _core.fisher_exact(0, 0, 0, 0) == 1.0


def test_fisher_is_symmetric():
    rng = random.Random(2)
    for _ in range(100):
        n1, n2 = rng.randrange(1, 60), rng.randrange(1, 60)
        k1, k2 = rng.randint(0, n1), rng.randint(0, n2)
        p = _core.fisher_exact(k1, n1, k2, n2)
        assert _core.fisher_exact(k2, n2, k1, n1) == pytest.approx(p, rel=1e-12)
        assert _core.fisher_exact(n1 - k1, n1, n2 - k2, n2) == pytest.approx(p, rel=1e-12)


def test_welch_matches_the_normal_approximation():
    rng = random.Random(3)
    cases = [([], [1.0, 2.0]), ([1.0], [1.0, 2.0]), ([2.0, 2.0], [2.0, 2.0]), ([1.0, 1.0], [3.0, 3.0])]
    for _ in range(300):
        na, nb = rng.randrange(0, 40), rng.randrange(0, 40)
        shift = rng.choice([0.0, 0.3, 1.0, 3.0])
        cases.append(([rng.gauss(0, 1) for _ in range(na)], [rng.gauss(shift, 2) for _ in range(nb)]))
        cases.append(([float(rng.randrange(6)) for _ in range(na)], [float(rng.randrange(6)) for _ in range(nb)]))
    for a, b in cases:
        assert _core.welch_z_p(a, b) == pytest.approx(welch_ref(a, b), rel=1e-9, abs=1e-300), (a, b)
    # Zero variance on both sides: equal means are no evidence, different means certain.
    assert _core.welch_z_p([2.0, 2.0], [2.0, 2.0, 2.0]) == 1.0
    assert _core.welch_z_p([1.0, 1.0], [3.0, 3.0]) == 0.0


def test_bootstrap_is_seeded_and_brackets_the_mean():
    v = [float(i % 5) for i in range(200)]
    lo, hi = _core.bootstrap_mean_ci(v)
    assert lo < 2.0 < hi and hi - lo < 0.6
    assert _core.bootstrap_mean_ci(v) == _core.bootstrap_mean_ci(v, n_boot=2000, seed=0)
    assert _core.bootstrap_mean_ci(v, seed=3) == _core.bootstrap_mean_ci(v, seed=3)
    assert _core.bootstrap_mean_ci([1.0] * 10, n_boot=100) == (1.0, 1.0)
    assert all(math.isnan(x) for x in _core.bootstrap_mean_ci([]))


def test_wilson_interval_is_kept():
    lo, hi = _core.wilson_interval(8, 10)
    assert lo == pytest.approx(0.4901625, abs=1e-6) and hi == pytest.approx(0.9433178, abs=1e-6)
    assert _core.wilson_interval(0, 0) == (0.0, 1.0)


def test_bad_input_raises_typed_errors():
    with pytest.raises(errors.ConfigError, match="k1"):
        _core.fisher_exact(11, 10, 2, 10)
    with pytest.raises(errors.ConfigError, match="k2"):
        _core.fisher_exact(1, 10, 3, 2)
    with pytest.raises(errors.NonFiniteError, match="a"):
        _core.welch_z_p([1.0, float("nan")], [1.0, 2.0])
    with pytest.raises(errors.NonFiniteError, match="b"):
        _core.welch_z_p([1.0, 2.0], [float("inf"), 2.0])
    with pytest.raises(errors.NonFiniteError):
        _core.bootstrap_mean_ci([1.0, float("nan")])
    with pytest.raises(OverflowError):
        _core.mcnemar_exact(-1, 3)
