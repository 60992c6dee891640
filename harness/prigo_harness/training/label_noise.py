"""How much of PANet's held-out error the demonstrations' own action noise explains.

The scripted experts add Gaussian noise (std ``noise``, 0.05 by default) to the six arm
dimensions of every action, so Eq. 2's label of a step is partly random wherever the
clean action lies near a threshold: a lateral move's push/pull is the sign of a
near-zero x1, a slow approach flips between idle and a move, a small wrist turn
between rotation and none. No predictor of the label from the observation can beat

    ceiling = mean over steps of max_c P(label = c | clean action),

the accuracy of always naming the most likely label of the noisy action. The clean
action is not stored, so it is estimated by a centred moving average of the recorded
actions over ``window`` steps (the experts' actions change smoothly between waypoints),
and P is estimated by ``samples`` fresh noise draws, clipped to [-1, 1] as the expert
clips. It is an estimate: the average keeps a residual noise of about noise/sqrt(window)
and blurs the first steps of a move.

Example (two demos of pressing the button, ~5 s):
    >>> import tempfile
    >>> from prigo_harness.training import demos
    >>> from prigo_harness.training.train import read_demos
    >>> from prigo_harness.training.label_noise import noise_ceiling
    >>> out = tempfile.mkdtemp()
    >>> demos.main(["--suite", "libero_goal", "--tasks", "press_the_button", "--episodes", "2",
    ...             "--out", out, "--no-progress"])
    0
    >>> d = read_demos(f"{out}/libero_goal.hdf5")
    >>> round(noise_ceiling(d, "full", episodes=[0, 1]), 2)
    0.84
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Sequence

import numpy as np

from .. import method

if TYPE_CHECKING:
    from .train import DemoArrays

ARM_DIMS = 6


def held_out(n_episodes: int, every: int = 5) -> list[int]:
    """The episodes PANet training holds out (every ``every``-th, as the Rust trainer)."""
    return [e for e in range(n_episodes) if every > 0 and e % every == every - 1]


def smoothed(actions: np.ndarray, window: int) -> np.ndarray:
    """Centred moving average of the arm dimensions (edges use the available steps)."""
    out = actions.copy()
    n = len(actions)
    half = window // 2
    csum = np.vstack([np.zeros((1, ARM_DIMS)), np.cumsum(actions[:, :ARM_DIMS], axis=0)])
    lo = np.clip(np.arange(n) - half, 0, n)
    hi = np.clip(np.arange(n) + half + 1, 0, n)
    out[:, :ARM_DIMS] = (csum[hi] - csum[lo]) / (hi - lo)[:, None]
    return out


def noise_ceiling(d: "DemoArrays", taxonomy: str, episodes: Sequence[int] | None = None, *, window: int = 5,
                  samples: int = 64, seed: int = 0) -> float:
    """Estimated best accuracy of any predictor of the hard labels of ``episodes``
    (default: PANet's held-out ones), given the demos' recorded noise level."""
    rng = np.random.default_rng(seed)
    trans, rot, grip = d.thresholds
    eps = held_out(len(d.episode_ends)) if episodes is None else list(episodes)
    best, total = 0.0, 0
    for e in eps:
        start = d.episode_ends[e - 1] if e > 0 else 0
        acts = d.actions[start:d.episode_ends[e]]
        clean = smoothed(acts, window)
        draws = np.repeat(clean[None], samples, axis=0)
        draws[..., :ARM_DIMS] = np.clip(draws[..., :ARM_DIMS] + rng.normal(0.0, d.noise[e], draws[..., :ARM_DIMS].shape), -1, 1)
        labels = method.hard_labels(draws, trans=trans, rot=rot, grip=grip, taxonomy=taxonomy)  # samples x T
        counts = np.stack([np.bincount(col, minlength=8) for col in labels.T])
        best += float(counts.max(axis=1).sum()) / samples
        total += len(acts)
    return best / max(total, 1)
