"""The label-noise ceiling of PANet's accuracy (prigo_harness.training.label_noise)."""

import numpy as np

from prigo_harness.training.label_noise import held_out, noise_ceiling, smoothed
from prigo_harness.training.train import DemoArrays


def demos(actions, noise):
    n = len(actions)
    a = np.asarray(actions, float)
    return DemoArrays("libero_goal", np.zeros((n, 10)), a, [n // 2, n], ["a", "a"], ["t", "t"],
                      (0.1, 0.15, 0.5), "mem", [noise, noise], a, "executed")


def test_smoothed_keeps_a_ramp_and_the_gripper():
    a = np.zeros((9, 7))
    a[:, 1] = np.arange(9) * 0.1
    a[:, 6] = [-1, 1] * 4 + [-1]
    s = smoothed(a, 5)
    assert np.allclose(s[2:7, 1], a[2:7, 1]) and np.array_equal(s[:, 6], a[:, 6])
    assert np.isclose(s[0, 1], np.mean(a[:3, 1]))


def test_no_noise_means_no_ceiling():
    a = np.zeros((20, 7))
    a[:, 0] = 0.5
    assert noise_ceiling(demos(a, 0.0), "full", [0, 1]) == 1.0


def test_a_lateral_move_is_a_coin_flip_between_push_and_pull():
    """x = (0, 0.5, 0): Eq. 2 decides push vs pull by the sign of x1, which the noise draws."""
    a = np.zeros((40, 7))
    a[:, 1] = 0.5
    d = demos(a, 0.05)
    assert abs(noise_ceiling(d, "full", [0, 1], samples=400) - 0.5) < 0.05
    # One translation class: only the rotation noise is left, |r| > 0.15 for r ~ N(0, 0.05^2 I),
    # i.e. chi2(3) > 9, p = 0.029.
    assert abs(noise_ceiling(d, "no_push_pull", [0, 1], samples=400) - (1 - 0.029)) < 0.01
    assert held_out(10) == [4, 9]
