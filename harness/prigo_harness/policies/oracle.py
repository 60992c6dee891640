"""The oracle target: PANet's interface answered by the simulator.

For each chunk, :class:`OraclePredictor` copies the real env's simulator state into a
scratch env of the same task, lets a fresh scripted expert act from that state for the
chunk's H steps (noise-free: the expert's *intended* actions), labels those actions with
the core's hard labels (Eq. 2) in the arm's taxonomy and returns them one-hot, smoothed
by ``smoothing``, as the guidance target (H x C). The real env is never touched. With
``flip`` > 0 each position's class is replaced, with that probability, by another class
drawn uniformly (seeded by the episode): the target's accuracy becomes a knob, so the
gain of guidance can be measured as a function of it.

The expert decides from the state which stage of its plan it is in, so it can take
over wherever the policy has brought the scene (``envs/experts.py``).

Example:
    >>> import numpy as np
    >>> from prigo_harness import envs
    >>> from prigo_harness.policies.oracle import OraclePredictor
    >>> env, scratch = envs.make("libero_goal", task=0), envs.make("libero_goal", task=0)
    >>> oracle = OraclePredictor(env, scratch, horizon=16, taxonomy="full")
    >>> obs, info = env.reset(seed=0, options={"init_state": 0})
    >>> oracle.reset(obs)
    >>> p = oracle.predict(obs, info["instruction"])
    >>> p.shape, bool(np.allclose(p.sum(axis=1), 1.0)), oracle.last_labels[:4].tolist()
    ((16, 8), True, [5, 6, 6, 6])
    >>> env.close(); scratch.close()
"""

from __future__ import annotations

from typing import Any, Optional

import numpy as np

from .. import method
from ..errors import ConfigError
from ..vocabulary import DEFAULT_THRESHOLDS, Thresholds


def check_smoothing(smoothing: float, who: str) -> float:
    """``smoothing`` (the eps of a one-hot target) if it lies in [0, 1), else a ConfigError."""
    if not 0.0 <= smoothing < 1.0:
        raise ConfigError(f"{who} smoothing must be in [0, 1), got {smoothing}")
    return float(smoothing)


def smoothed_one_hot(labels: np.ndarray, n_classes: int, smoothing: float) -> np.ndarray:
    """len(labels) x C: each position's class at 1 - eps + eps / C, eps / C elsewhere (the
    oracle's and the placebo's target)."""
    labels = np.asarray(labels, dtype=np.int64)
    target = np.full((len(labels), n_classes), smoothing / n_classes)
    target[np.arange(len(labels)), labels] += 1.0 - smoothing
    return target


def copy_sim_state(src: Any, dst: Any) -> None:
    """``dst``'s physics, solver warm start, gripper command memory and task progress set
    to ``src``'s (both unwrapped :class:`~prigo_harness.envs.gym_env.SuiteEnv` of one task)."""
    a, b = src.sim_env, dst.sim_env
    b.sim.set_state_from_flattened(a.sim.get_state().flatten())
    # The solver starts from the last accelerations; without them the copy's first step
    # stops elsewhere within the solver's tolerance.
    b.sim.data.qacc_warmstart[:] = a.sim.data.qacc_warmstart
    b.sim.forward()
    b.robots[0].gripper["right"].current_action = np.array(a.robots[0].gripper["right"].current_action)
    # The episode's progress: a chain's current subtask decides the plan, and the steps
    # taken tell a fresh expert to take over rather than start the plan from its top.
    dst.steps = src.steps
    for attr in ("subtask_index", "chain_index"):
        if hasattr(src, attr):
            setattr(dst, attr, getattr(src, attr))
    dst.latches = type(src.latches)(**vars(src.latches))
    dst.start = src.start


class OraclePredictor:
    """A :class:`~prigo_harness.policies.wrapper.PrimitivePredictor` whose target is the
    primitive of the scripted expert's intended action at each chunk position.

    Args:
        env: the episode's env (read only; a Gymnasium env of this package or its unwrapped form).
        scratch: a second env of the same suite and task (or chain), used for the look-ahead.
        horizon: chunk length H (the policy's).
        taxonomy: the guided arm's taxonomy (full, no_push_pull, no_hybrid).
        thresholds: hard-label thresholds (the policy's PANet's, for a fair comparison).
        smoothing: epsilon of the one-hot target: (1 - eps) on the class, eps / C spread.
        flip: probability per position of replacing the class with another, uniformly.
        seed: seed of the flips (the episode's env seed, so paired arms agree).
    """

    #: The core's action layout preset the look-ahead's actions are labelled in.
    layout = "libero"

    def __init__(
        self, env: Any, scratch: Any, horizon: int, taxonomy: str, thresholds: Thresholds = DEFAULT_THRESHOLDS,
        smoothing: float = 0.05, flip: float = 0.0, seed: Optional[int] = None,
    ) -> None:
        check_smoothing(smoothing, "oracle")
        if not 0.0 <= flip <= 1.0:
            raise ConfigError(f"oracle flip must be in [0, 1], got {flip}")
        self.env, self.scratch = env.unwrapped, scratch.unwrapped
        if self.scratch is self.env:
            raise ConfigError("the oracle's scratch env must be another env than the episode's")
        self.horizon, self.taxonomy = int(horizon), taxonomy
        self.thresholds = Thresholds(*thresholds)
        self.n_classes = len(method.class_names(taxonomy))
        self.smoothing, self.flip = float(smoothing), float(flip)
        self._rng = np.random.default_rng(seed)
        self.last_labels = np.zeros(0, dtype=np.int64)
        #: The last look-ahead's intended actions (H x 7; ``panet-dagger`` records them).
        self.last_actions = np.zeros((0, 7))

    def reset(self, obs: Any, seed: Optional[int] = None) -> None:
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        if self.scratch.task_spec.index != self.env.task_spec.index or self.scratch.suite.name != self.env.suite.name:
            raise ConfigError("the oracle's scratch env must hold the episode's suite and task")

    def observe(self, obs: Any) -> None:
        pass

    def intended_actions(self) -> np.ndarray:
        """H x 7: what a fresh expert does from the current state, stepped in the scratch env."""
        from ..envs.experts import Expert

        copy_sim_state(self.env, self.scratch)
        expert = Expert(self.scratch)
        out = []
        for _ in range(self.horizon):
            a = np.asarray(expert.act(None), dtype=np.float64)
            out.append(a)
            self.scratch.sim_env.step_unobserved(a)  # the expert reads the simulator, not observations
        return np.stack(out)

    def predict(self, obs: Any, instruction: str) -> np.ndarray:
        """H x C: the smoothed one-hot target of each chunk position."""
        actions = self.intended_actions()
        self.last_actions = actions
        t = self.thresholds
        # The look-ahead is a trajectory of its own: its first action's previous width is
        # its own (a grasp exactly at a chunk boundary is labelled by its motion).
        labels = np.asarray(method.hard_labels(actions, trans=t.trans, rot=t.rot, grip=t.grip, taxonomy=self.taxonomy,
                                             layout=method.ActionLayout.preset(self.layout)), dtype=np.int64)
        if self.flip > 0:
            flips = self._rng.random(len(labels)) < self.flip
            other = (labels + self._rng.integers(1, self.n_classes, len(labels))) % self.n_classes
            labels = np.where(flips, other, labels)
        self.last_labels = labels
        return smoothed_one_hot(labels, self.n_classes, self.smoothing)
