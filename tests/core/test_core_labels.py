"""Hard labels, soft distributions and poses through the Python bindings."""

import numpy as np
import pytest

from prigo_harness import errors, method

THR = dict(trans=0.1, rot=0.1, grip=0.1)


def act(x=(0, 0, 0), r=(0, 0, 0), g=-1.0):
    return np.array([*x, *r, g], dtype=float)


def test_eq2_cases_and_conventions():
    traj = np.stack(
        [
            act(),  # idle (first action: its own width)
            act(g=1.0),  # closes: grasp
            act(x=(0.3, 0, 0), g=1.0),  # push
            act(x=(-0.3, 0, 0), g=1.0),  # pull
            act(r=(0, 0, 0.4), g=1.0),  # rotation
            act(x=(0.3, 0, 0), r=(0.4, 0, 0), g=1.0),  # push+rotation
            act(x=(-0.3, 0, 0), r=(0.4, 0, 0), g=1.0),  # pull+rotation
            act(g=-1.0),  # opens: release
            act(x=(0, 0, -0.3)),  # vertical move, x1 = 0: push by convention
        ]
    )
    assert method.hard_labels(traj, **THR).tolist() == [0, 1, 3, 4, 5, 6, 7, 2, 3]
    npp = method.hard_labels(traj, **THR, taxonomy="no_push_pull").tolist()
    assert npp == [0, 1, 3, 3, 4, 5, 5, 2, 3]
    # Width convention: g is the width itself, so g 1 -> 0 closes.
    w = np.stack([act(g=1.0), act(g=0.0)])
    assert method.hard_labels(w, **THR, gripper="width").tolist() == [0, 1]
    assert method.class_names("no_hybrid") == ["idle", "grasp", "release", "push", "pull", "rotation"]


def test_prev_width_and_batches():
    a = np.stack([act(g=1.0), act(g=1.0)])
    assert method.hard_labels(a, **THR).tolist() == [0, 0]
    # A chunk after an open gripper (width 1): the first action grasps.
    assert method.hard_labels(a, **THR, prev_width=1.0).tolist() == [1, 0]
    batch = np.stack([a, a])
    out = method.hard_labels(batch, **THR, prev_width=np.array([1.0, 0.0]))
    assert out.shape == (2, 2) and out.tolist() == [[1, 0], [0, 0]]
    assert method.hard_labels(a.astype(np.float32), **THR).dtype == np.int64


def test_no_hybrid_goes_to_the_dominant_part():
    t = np.stack([act(x=(0.5, 0, 0), r=(0.2, 0, 0)), act(x=(0.2, 0, 0), r=(0.5, 0, 0))])
    assert method.hard_labels(t, **THR, taxonomy="no_hybrid").tolist() == [3, 5]


@pytest.mark.parametrize(
    "kwargs, exc",
    [
        (dict(trans=0.0, rot=0.1, grip=0.1), errors.ConfigError),
        (dict(trans=0.1, rot=-1.0, grip=0.1), errors.ConfigError),
        (dict(trans=0.1, rot=0.1, grip=float("inf")), errors.ConfigError),
        (dict(**THR, taxonomy="coarse"), errors.ConfigError),
        (dict(**THR, gripper="open_positive"), errors.ConfigError),
    ],
)
def test_bad_options_are_typed(kwargs, exc):
    with pytest.raises(exc):
        method.hard_labels(np.zeros((2, 7)), **kwargs)


def test_bad_arrays_are_typed():
    with pytest.raises(errors.ShapeError):
        method.hard_labels(np.zeros((2, 6)), **THR)
    with pytest.raises(errors.ShapeError):
        method.hard_labels(np.zeros(7), **THR)
    bad = np.zeros((2, 7))
    bad[1, 3] = np.nan
    with pytest.raises(errors.NonFiniteError, match="index 10"):
        method.hard_labels(bad, **THR)
    with pytest.raises(errors.ShapeError):
        method.hard_labels(np.zeros((2, 2, 7)), **THR, prev_width=np.zeros(3))
    with pytest.raises(errors.ShapeError):
        method.hard_labels(np.array([["a"] * 7]), **THR)
    assert issubclass(errors.ShapeError, ValueError)


def test_soft_distributions_and_merges():
    rng = np.random.default_rng(0)
    chunk = rng.normal(size=(3, 5, 7)) * 0.3
    full = method.soft_distribution(chunk, prev_width=0.5, temperature=0.7)
    assert full.shape == (3, 5, 8)
    np.testing.assert_allclose(full.sum(-1), 1.0, rtol=1e-12)
    merged = method.soft_distribution(chunk, prev_width=0.5, temperature=0.7, taxonomy="no_push_pull")
    np.testing.assert_allclose(merged[..., 3], full[..., 3] + full[..., 4], rtol=1e-12)
    np.testing.assert_allclose(merged[..., 5], full[..., 6] + full[..., 7], rtol=1e-12)
    nh = method.soft_distribution(chunk, prev_width=0.5, temperature=0.7, taxonomy="no_hybrid")
    np.testing.assert_allclose(nh, full[..., :6] / full[..., :6].sum(-1, keepdims=True), rtol=1e-10)
    with pytest.raises(errors.ConfigError, match="thresholds"):
        method.soft_distribution(chunk, prev_width=0.5, temperature=1.0, scores="calibrated")
    with pytest.raises(errors.ConfigError, match="temperature"):
        method.soft_distribution(chunk, prev_width=0.5, temperature=0.0)
    cal = method.soft_distribution(chunk, prev_width=0.5, temperature=0.2, scores="calibrated", thresholds=(0.1, 0.1, 0.1))
    labels = method.hard_labels(chunk, **THR, prev_width=0.5)
    assert (cal.argmax(-1) == labels).mean() > 0.8


@pytest.mark.parametrize("taxonomy", ["full", "no_push_pull", "no_hybrid"])
def test_calibrated_agreement_at_least_99_percent(taxonomy):
    for gripper in ["close_positive", "width"]:
        a = method.label_agreement(
            trans=0.2, rot=0.15, grip=0.1, layout=method.ActionLayout(gripper_convention=gripper),
            taxonomy=taxonomy, scores="calibrated", temperature=1.0, n=20000,
        )
        assert a >= 0.99, (gripper, a)


def test_pose_round_trip_with_quaternions():
    rng = np.random.default_rng(1)
    deltas = np.clip(rng.normal(size=(30, 6)) * 0.3, -1.0, 1.0)
    p, rmats = method.delta_to_absolute(np.zeros(3), np.eye(3), deltas)
    np.testing.assert_allclose(method.absolute_to_delta(p, rmats), deltas, atol=1e-9)
    # The same rotations as xyzw quaternions (via the standard matrix -> quaternion map).
    def quat_xyzw(m):
        w = np.sqrt(max(0.0, 1 + m[0, 0] + m[1, 1] + m[2, 2])) / 2
        x = np.copysign(np.sqrt(max(0.0, 1 + m[0, 0] - m[1, 1] - m[2, 2])) / 2, m[2, 1] - m[1, 2])
        y = np.copysign(np.sqrt(max(0.0, 1 - m[0, 0] + m[1, 1] - m[2, 2])) / 2, m[0, 2] - m[2, 0])
        z = np.copysign(np.sqrt(max(0.0, 1 - m[0, 0] - m[1, 1] + m[2, 2])) / 2, m[1, 0] - m[0, 1])
        return [x, y, z, w]
    q = np.array([quat_xyzw(m) for m in rmats])
    np.testing.assert_allclose(method.absolute_to_delta(p, q), deltas, atol=1e-7)
    np.testing.assert_allclose(method.absolute_to_delta(p, q[:, [3, 0, 1, 2]], quat_order="wxyz"), deltas, atol=1e-7)
    # Labels work on the recovered deltas plus a gripper column.
    acts = np.concatenate([method.absolute_to_delta(p, q), -np.ones((30, 1))], axis=1)
    assert method.hard_labels(acts, **THR).shape == (30,)
    with pytest.raises(errors.ShapeError):
        method.absolute_to_delta(p, q[:, :3])
    with pytest.raises(errors.ConfigError):
        method.absolute_to_delta(p, np.zeros_like(q))
    with pytest.raises(errors.ConfigError):
        method.absolute_to_delta(p, q, quat_order="zyxw")
