"""A vectorized numpy implementation of the paper's guidance loss and its gradient.

It is an independent cross-check of the Rust core (tests compare the two) and the
baseline the core benchmark measures against. It covers the default setting only: the
paper's scores, the full taxonomy, LIBERO's layout and gripper convention.

Example:
    >>> import numpy as np
    >>> from prigo_harness.reference import paper_loss_grad
    >>> loss, grad = paper_loss_grad(np.zeros((1, 16, 7)), np.full((1, 16, 8), 1 / 8), np.ones(1), 1.0)
    >>> grad.shape
    (1, 16, 7)
"""

from __future__ import annotations

from typing import Tuple

import numpy as np


def paper_loss_grad(
    chunk: np.ndarray, target: np.ndarray, prev_width: np.ndarray, temperature: float, eps: float = 1e-6
) -> Tuple[np.ndarray, np.ndarray]:
    """Loss per batch element and dL/dchunk for B x H x 7 chunks and B x H x 8 targets."""
    x, r, g = chunk[..., 0:3], chunk[..., 3:6], chunk[..., 6]
    w = 0.5 * (1.0 - g)
    wp = np.concatenate([prev_width[:, None], w[:, :-1]], axis=1)
    dw = w - wp
    nx = np.sqrt((x * x).sum(-1) + eps * eps)
    nr = np.sqrt((r * r).sum(-1) + eps * eps)
    adw = np.sqrt(dw * dw + eps * eps)
    x1 = x[..., 0]
    f = np.stack([-(nx + nr + adw), -dw, dw, x1, -x1, nr - nx, x1 + nr, -x1 + nr], axis=-1)
    z = f / temperature
    zmax = z.max(-1, keepdims=True)
    logp = z - (zmax + np.log(np.exp(z - zmax).sum(-1, keepdims=True)))
    horizon = chunk.shape[1]
    loss = -(target * logp).sum(-1).mean(-1)
    dz = (target.sum(-1, keepdims=True) * np.exp(logp) - target) / (temperature * horizon)
    d_nx = -dz[..., 0] - dz[..., 5]
    d_nr = -dz[..., 0] + dz[..., 5] + dz[..., 6] + dz[..., 7]
    d_dw = -dz[..., 0] * dw / adw - dz[..., 1] + dz[..., 2]
    d_x1 = dz[..., 3] - dz[..., 4] + dz[..., 6] - dz[..., 7]
    grad = np.empty_like(chunk)
    grad[..., 0:3] = d_nx[..., None] * x / nx[..., None]
    grad[..., 0] += d_x1
    grad[..., 3:6] = d_nr[..., None] * r / nr[..., None]
    # w_k is also the previous width of action k + 1.
    d_w = d_dw.copy()
    d_w[:, :-1] -= d_dw[:, 1:]
    grad[..., 6] = -0.5 * d_w
    return loss, grad
