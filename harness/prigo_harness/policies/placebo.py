"""The placebo target: guidance toward a primitive drawn at random, the control of pg.

Each calibrated guided update has about a fixed length (the step rule's bound), so only
its direction depends on the target. Guided toward a class that is never the expert's,
a policy may still gain: the nudge, not the primitive, would then be what moves the
outcome. The placebo arm separates the two. For each chunk :class:`PlaceboTarget` draws
one class uniformly from those the arm's taxonomy and the suite's action layout allow
(:meth:`ActionLayout.possible_classes`: no rotation class on Meta-World) and returns it
one-hot over the chunk, smoothed like the oracle's target, so the guidance settings,
step rule and window are pg's and the target's shape is the oracle's. The draws are
seeded by the episode's env seed, which its paired arms share: a rerun draws the same
classes. PANet still predicts on the same observations, so the record holds its argmax
beside the drawn class (``timeline.placebo``).

Example:
    >>> import numpy as np
    >>> class Constant:  # any PrimitivePredictor: PANet in a run
    ...     taxonomy = "full"
    ...     def reset(self, obs): pass
    ...     def observe(self, obs): pass
    ...     def predict(self, obs, instruction): return np.full(8, 1 / 8)
    >>> t = PlaceboTarget(Constant(), horizon=4, layout="metaworld", seed=7)
    >>> t.reset(None)
    >>> p = t.predict(None, "")
    >>> p.shape, bool(np.allclose(p.sum(axis=1), 1.0)), int(t.last_class) in t.classes, t.classes
    ((4, 8), True, True, (0, 1, 2, 3, 4))
    >>> again = PlaceboTarget(Constant(), horizon=4, layout="metaworld", seed=7)
    >>> again.reset(None); int(again.predict(None, "").argmax(axis=1)[0]) == int(t.last_class)
    True
"""

from __future__ import annotations

from typing import Any, Optional

import numpy as np

from .. import method
from .oracle import check_smoothing, smoothed_one_hot

#: Mixed with the episode's env seed, so the placebo's draws are a stream of their own
#: (not the policy's noise, which the same seed also starts).
PLACEBO_STREAM = 0x504C4143


class PlaceboTarget:
    """A :class:`~prigo_harness.policies.wrapper.PrimitivePredictor` whose target is a
    class drawn uniformly per chunk; ``panet`` predicts beside it for the record.

    Args:
        panet: the arm's PANet (its taxonomy is the placebo's; its prediction is recorded).
        horizon: chunk length H (the policy's).
        layout: the suite's action-layout preset (``libero`` or ``metaworld``).
        smoothing: epsilon of the one-hot target, as the oracle's.
        seed: the episode's env seed (paired arms share it).
    """

    def __init__(self, panet: Any, horizon: int, layout: str = "libero", smoothing: float = 0.05,
                 seed: Optional[int] = None) -> None:
        check_smoothing(smoothing, "placebo")
        self.panet, self.taxonomy = panet, panet.taxonomy
        self.horizon, self.smoothing, self.seed = int(horizon), float(smoothing), seed
        self.n_classes = len(method.class_names(self.taxonomy))
        self.classes = tuple(method.ActionLayout.preset(layout).possible_classes(self.taxonomy))
        self.last_panet: Optional[np.ndarray] = None
        self.last_class = -1
        self._rng = self._stream()

    def _stream(self) -> np.random.Generator:
        return np.random.default_rng(None if self.seed is None else (int(self.seed), PLACEBO_STREAM))

    def reset(self, obs: Any) -> None:
        self._rng = self._stream()
        self.panet.reset(obs)

    def observe(self, obs: Any) -> None:
        self.panet.observe(obs)

    def predict(self, obs: Any, instruction: str) -> np.ndarray:
        """H x C: the drawn class's smoothed one-hot at every chunk position."""
        self.last_panet = self.panet.predict(obs, instruction)
        self.last_class = int(self._rng.choice(self.classes))
        return smoothed_one_hot(np.full(self.horizon, self.last_class), self.n_classes, self.smoothing)
