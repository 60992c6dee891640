"""The paper's method from Python, run by the Rust core (``_core``, built from
``rust/core``): hard labels (Eq. 2), soft distributions (Def. 3.2), the guidance loss and
gradient, samplers whose whole loop runs in Rust, and the action-delta conversions.

Arrays may be float32 or float64 (integers are accepted and read as float64); results
come back in the input's float dtype. Bad input raises a subclass of
:class:`prigo_harness.errors.PriGoError`.

Conventions (see ``rust/core/src/primitive.rs`` and ``soft.rs``):

* actions are ``(dx, dy, dz, rx, ry, rz, g)`` by default (:class:`ActionLayout`), the
  first translation component is "forward" (positive = push);
* ``gripper="close_positive"``: g in [-1, 1], +1 closes, width ``w = (1 - g) / 2``
  (LIBERO / robosuite); ``gripper="width"``: ``w = g``;
* the previous width of a trajectory's first action is its own width; inside a sampled
  chunk it is the last executed action's width (``prev_width``);
* the guidance loss is the mean over the chunk of cross-entropy(target, soft(a)); its
  gradient is that of each batch element's own loss.

Example:
    >>> import numpy as np
    >>> from prigo_harness import method
    >>> a = np.zeros((3, 7)); a[1, 0] = 0.5; a[2, 6] = 1.0
    >>> method.hard_labels(a, trans=0.1, rot=0.1, grip=0.1).tolist()
    [0, 3, 1]
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Optional, Sequence, Tuple, Union

import numpy as np

from . import _core
from .errors import ShapeError

ActionLayout = _core.ActionLayout
Guidance = _core.Guidance
class_names = _core.class_names
label_agreement = _core.label_agreement

ArrayLike = Union[np.ndarray, Sequence[float], float]
Thresholds = Tuple[float, float, float]

__all__ = [
    "ActionLayout",
    "Guidance",
    "Sampler",
    "SampleResult",
    "class_names",
    "hard_labels",
    "soft_distribution",
    "guidance_loss_grad",
    "label_agreement",
    "absolute_to_delta",
    "delta_to_absolute",
]


def _float(x: ArrayLike, what: str) -> Tuple[np.ndarray, np.dtype]:
    """C-contiguous float64 copy of `x` and the float dtype to answer in."""
    a = np.asarray(x)
    if a.dtype.kind == "f":
        out = a.dtype if a.dtype in (np.float32, np.float64) else np.dtype(np.float64)
    elif a.dtype.kind in "iub":
        out = np.dtype(np.float64)
    else:
        raise ShapeError(f"{what}: expected a real-valued array, got dtype {a.dtype}")
    return np.asarray(a, dtype=np.float64, order="C"), out


def _layout(layout: Optional[ActionLayout], gripper: str) -> ActionLayout:
    return layout if layout is not None else ActionLayout(gripper_convention=gripper)


def _prev_width(prev_width: Optional[ArrayLike], batch: int) -> Optional[np.ndarray]:
    """None, a scalar for every batch element, or one width per element."""
    if prev_width is None:
        return None
    pw, _ = _float(prev_width, "prev_width")
    if pw.ndim == 0:
        pw = np.full(batch, float(pw))
    return pw


def _chunk3(chunk: ArrayLike, what: str) -> Tuple[np.ndarray, np.dtype, bool]:
    """Chunk as B x H x A; a 2-D H x A chunk is one batch element."""
    c, dtype = _float(chunk, what)
    single = c.ndim == 2
    if single:
        c = c[None]
    if c.ndim != 3:
        raise ShapeError(f"{what}: expected (B, H, A) or (H, A), got shape {c.shape}")
    return c, dtype, single


def hard_labels(
    actions: ArrayLike,
    *,
    trans: float,
    rot: float,
    grip: float,
    gripper: str = "close_positive",
    taxonomy: str = "full",
    prev_width: Optional[ArrayLike] = None,
    layout: Optional[ActionLayout] = None,
) -> np.ndarray:
    """Hard primitive labels (paper Eq. 2) of one trajectory (T x A) or a batch (B x T x A).

    ``prev_width`` is the width before each trajectory's first action (a scalar or B
    values); ``None`` uses the first action's own width. Returns int64 ids of
    ``taxonomy`` ("full", "no_push_pull" or "no_hybrid"), shaped like ``actions[..., 0]``.
    """
    a, _ = _float(actions, "actions")
    single = a.ndim == 2
    if single:
        a = a[None]
    if a.ndim != 3:
        raise ShapeError(f"actions: expected (T, A) or (B, T, A), got shape {a.shape}")
    labels = _core.hard_labels(
        a,
        trans=trans,
        rot=rot,
        grip=grip,
        layout=_layout(layout, gripper),
        taxonomy=taxonomy,
        prev_width=_prev_width(prev_width, a.shape[0]),
    ).astype(np.int64)
    return labels[0] if single else labels


def soft_distribution(
    chunk: ArrayLike,
    *,
    prev_width: ArrayLike,
    temperature: float,
    taxonomy: str = "full",
    scores: str = "paper",
    gripper: str = "close_positive",
    thresholds: Optional[Thresholds] = None,
    layout: Optional[ActionLayout] = None,
) -> np.ndarray:
    """Soft primitive distributions softmax(f(a) / temperature) (Def. 3.2): B x H x C.

    ``scores`` is "paper" (the paper's eight scores) or "calibrated" (argmax follows
    Eq. 2; needs ``thresholds=(trans, rot, grip)``).
    """
    c, dtype, single = _chunk3(chunk, "chunk")
    p = _core.soft_distribution(
        c,
        prev_width=_prev_width(prev_width, c.shape[0]),
        temperature=temperature,
        layout=_layout(layout, gripper),
        taxonomy=taxonomy,
        scores=scores,
        thresholds=thresholds,
    ).astype(dtype)
    return p[0] if single else p


def guidance_loss_grad(
    chunk: ArrayLike,
    target: ArrayLike,
    *,
    prev_width: ArrayLike,
    temperature: float,
    taxonomy: str = "full",
    scores: str = "paper",
    gripper: str = "close_positive",
    thresholds: Optional[Thresholds] = None,
    layout: Optional[ActionLayout] = None,
) -> Tuple[np.ndarray, np.ndarray]:
    """Guidance loss L_PG per batch element and its gradient dL/dchunk.

    ``chunk`` is B x H x A in physical units, ``target`` B x H x C (or B x C, broadcast
    over the chunk). L_b = mean_k CE(target_bk, soft(a_bk)); guidance descends it.
    """
    c, dtype, single = _chunk3(chunk, "chunk")
    t, _ = _float(target, "target")
    if single:
        t = t[None]  # H x C -> 1 x H x C, C -> 1 x C
    loss, grad = _core.guidance_loss_grad(
        c,
        t,
        prev_width=_prev_width(prev_width, c.shape[0]),
        temperature=temperature,
        layout=_layout(layout, gripper),
        taxonomy=taxonomy,
        scores=scores,
        thresholds=thresholds,
    )
    grad = grad.astype(dtype)
    return (loss, grad[0]) if single else (loss, grad)


def absolute_to_delta(positions: ArrayLike, orientations: ArrayLike, *, quat_order: str = "xyzw") -> np.ndarray:
    """Delta actions (T-1) x 6 (translation, base-frame axis-angle) from absolute poses.

    ``orientations`` are T x 4 quaternions (``quat_order`` "xyzw" as in robosuite or
    "wxyz" as in MuJoCo) or T x 3 x 3 rotation matrices.
    """
    p, _ = _float(positions, "positions")
    o, _ = _float(orientations, "orientations")
    return _core.absolute_to_delta(p, o, quat_order=quat_order)


def delta_to_absolute(p0: ArrayLike, r0: ArrayLike, deltas: ArrayLike) -> Tuple[np.ndarray, np.ndarray]:
    """Integrates N x 6 deltas from (p0, R0): (N+1) x 3 positions, (N+1) x 3 x 3 rotations."""
    return _core.delta_to_absolute(_float(p0, "p0")[0], _float(r0, "r0")[0], _float(deltas, "deltas")[0])


Denoiser = Callable[[np.ndarray, float], np.ndarray]


@dataclass(frozen=True)
class SampleResult:
    """A sampled chunk and the guidance statistics of its guided steps.

    ``stats`` holds ``step`` and ``eta`` (one value per guided step) and ``loss_before``,
    ``loss_after``, ``grad_norm``, ``step_len`` (the largest move of one action, physical
    units), ``halvings`` and ``rejected`` (the step rule's, see ``Guidance``) (guided
    steps x B); it is empty without guidance.
    """

    sample: np.ndarray
    stats: dict = field(default_factory=dict)


class Sampler:
    """A DDPM, DDIM or flow-Euler sampler whose loop runs in Rust.

    The denoiser is any callable ``f(sample: ndarray[B, H, A], t: float) -> ndarray``
    called once per step (diffusion: ``t`` is the integer training timestep; flow: the
    time in [0, 1]). It receives float32 arrays unless ``float32=False``.

    Example:
        >>> import numpy as np
        >>> from prigo_harness.method import Sampler
        >>> s = Sampler.flow_euler(steps=10)
        >>> s.sample(lambda x, t: -x, batch=1, horizon=16, action_dim=7, seed=0).sample.shape
        (1, 16, 7)
    """

    def __init__(self, native: "_core.Sampler") -> None:
        self._native = native

    @classmethod
    def ddpm(cls, **options) -> "Sampler":
        """DDPM; options as diffusers' DDPMScheduler (defaults: Diffusion Policy's)."""
        return cls(_core.Sampler.ddpm(**options))

    @classmethod
    def ddim(cls, **options) -> "Sampler":
        """Deterministic DDIM (eta = 0); 10 inference steps by default."""
        return cls(_core.Sampler.ddim(**options))

    @classmethod
    def flow_euler(cls, **options) -> "Sampler":
        """Forward Euler; ``steps`` and ``convention`` ("noise_at_zero" or "noise_at_one")."""
        return cls(_core.Sampler.flow_euler(**options))

    @property
    def kind(self) -> str:
        return self._native.kind

    @property
    def n_steps(self) -> int:
        return self._native.n_steps

    @property
    def times(self) -> list:
        return self._native.times

    def sample(
        self,
        denoiser: Denoiser,
        *,
        batch: int,
        horizon: int,
        action_dim: int,
        noise: Optional[ArrayLike] = None,
        seed: int = 0,
        guidance: Optional[Guidance] = None,
        target: Optional[ArrayLike] = None,
        prev_width: Optional[ArrayLike] = None,
        float32: bool = True,
    ) -> SampleResult:
        """Samples a B x H x A chunk from ``noise`` (or noise drawn from ``seed``).

        With ``guidance``, ``target`` (B x H x C or B x C, PANet's distribution) and
        ``prev_width`` (scalar or B widths of the last executed action) are required.
        The same seed gives the same noise with and without guidance.
        """
        n = None if noise is None else _float(noise, "noise")[0]
        t = None if target is None else _float(target, "target")[0]
        out, stats = self._native.sample(
            denoiser,
            batch=batch,
            horizon=horizon,
            action_dim=action_dim,
            noise=n,
            seed=seed,
            guidance=guidance,
            target=t,
            prev_width=_prev_width(prev_width, batch),
            float32=float32,
        )
        return SampleResult(sample=out.astype(np.float32) if float32 else out, stats=stats)

    def __repr__(self) -> str:
        return f"Sampler(kind={self.kind!r}, n_steps={self.n_steps})"
