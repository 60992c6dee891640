"""The guidance loss and gradient through the bindings: finite differences, an
independent numpy implementation, dtypes and bad input."""

import numpy as np
import pytest

from prigo_harness import errors, method
from prigo_harness.reference import paper_loss_grad

CONFIGS = [
    dict(taxonomy=t, scores=s, gripper=g)
    for t in ["full", "no_push_pull", "no_hybrid"]
    for s in ["paper", "calibrated"]
    for g in ["close_positive", "width"]
]


def n_classes(taxonomy):
    return 8 if taxonomy == "full" else 6


def random_case(rng, taxonomy, b=2, h=6):
    chunk = rng.normal(size=(b, h, 7)) * 0.3
    target = rng.dirichlet(np.ones(n_classes(taxonomy)), size=(b, h))
    prev = rng.uniform(size=b)
    return chunk, target, prev


@pytest.mark.parametrize("cfg", CONFIGS, ids=lambda c: "-".join(c.values()))
def test_gradient_matches_central_differences(cfg):
    rng = np.random.default_rng(3)
    chunk, target, prev = random_case(rng, cfg["taxonomy"])
    kw = dict(prev_width=prev, temperature=0.6, thresholds=(0.15, 0.12, 0.2), **cfg)
    loss, grad = method.guidance_loss_grad(chunk, target, **kw)
    fd = np.zeros_like(chunk)
    h = 1e-6
    for idx in np.ndindex(chunk.shape):
        up, dn = chunk.copy(), chunk.copy()
        up[idx] += h
        dn[idx] -= h
        fd[idx] = (method.guidance_loss_grad(up, target, **kw)[0].sum() - method.guidance_loss_grad(dn, target, **kw)[0].sum()) / (2 * h)
    assert np.linalg.norm(fd - grad) / np.linalg.norm(grad) < 1e-5


def test_matches_the_numpy_reference():
    rng = np.random.default_rng(4)
    for b in [1, 8]:
        chunk, target, prev = random_case(rng, "full", b=b, h=16)
        loss, grad = method.guidance_loss_grad(chunk, target, prev_width=prev, temperature=0.8)
        rl, rg = paper_loss_grad(chunk, target, prev, 0.8)
        np.testing.assert_allclose(loss, rl, rtol=1e-10)
        np.testing.assert_allclose(grad, rg, rtol=1e-8, atol=1e-12)


def test_broadcast_target_dtypes_and_single_chunks():
    rng = np.random.default_rng(5)
    chunk, target, prev = random_case(rng, "full", b=3, h=4)
    per_step = np.repeat(target[:, :1], 4, axis=1)
    a = method.guidance_loss_grad(chunk, per_step, prev_width=prev, temperature=1.0)
    b = method.guidance_loss_grad(chunk, target[:, 0], prev_width=prev, temperature=1.0)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
    l32, g32 = method.guidance_loss_grad(chunk.astype(np.float32), target, prev_width=prev, temperature=1.0)
    assert g32.dtype == np.float32
    l1, g1 = method.guidance_loss_grad(chunk[0], target[0], prev_width=prev[0], temperature=1.0)
    assert g1.shape == (4, 7)
    one = method.guidance_loss_grad(chunk[:1], target[:1], prev_width=prev[:1], temperature=1.0)
    np.testing.assert_array_equal(g1, one[1][0])
    np.testing.assert_array_equal(l1, one[0])


def test_bad_input_is_typed():
    rng = np.random.default_rng(6)
    chunk, target, prev = random_case(rng, "full")
    kw = dict(prev_width=prev, temperature=1.0)
    with pytest.raises(errors.ShapeError, match="target"):
        method.guidance_loss_grad(chunk, target[..., :6], **kw)
    with pytest.raises(errors.ShapeError, match="no_hybrid"):
        method.guidance_loss_grad(chunk, target, prev_width=prev, temperature=1.0, taxonomy="no_hybrid")
    bad = chunk.copy()
    bad[0, 1, 2] = np.inf
    with pytest.raises(errors.NonFiniteError, match="chunk"):
        method.guidance_loss_grad(bad, target, **kw)
    neg = target.copy()
    neg[0, 0, 0] = -0.1
    with pytest.raises(errors.ConfigError, match="non-negative"):
        method.guidance_loss_grad(chunk, neg, **kw)
    with pytest.raises(errors.ConfigError, match="temperature"):
        method.guidance_loss_grad(chunk, target, prev_width=prev, temperature=-1.0)
    with pytest.raises(errors.ConfigError, match="paper, calibrated"):
        method.guidance_loss_grad(chunk, target, prev_width=prev, temperature=1.0, scores="hard")
    with pytest.raises(errors.ShapeError, match="prev_width"):
        method.guidance_loss_grad(chunk, target, prev_width=np.zeros(5), temperature=1.0)
