# Type stubs of the native module prigo_harness._core (rust/py). tests/test_stubs.py
# checks that every public name and every parameter here matches the extension.
from typing import Any, Callable, List, Optional, Sequence, Tuple

import numpy as np
import numpy.typing as npt

__version__: str
#: Version of the episode-record schema `check_record` and `parse_records` enforce.
RECORD_SCHEMA_VERSION: int
#: Subtasks per chain: a chain record's `completed` is at most this.
CHAIN_LENGTH: int
ARMS: list  # of str: nopg, pg, oracle, placebo

F64 = npt.NDArray[np.float64]

class ActionLayout:
    def __init__(
        self,
        *,
        dim: int = 7,
        translation: Tuple[int, int, int] = (0, 1, 2),
        rotation: Optional[Tuple[int, int, int]] = (3, 4, 5),
        gripper: int = 6,
        forward: int = 0,
        gripper_convention: str = "close_positive",
    ) -> None: ...
    @property
    def dim(self) -> int: ...
    @property
    def translation(self) -> Tuple[int, int, int]: ...
    @staticmethod
    def preset(name: str) -> "ActionLayout": ...
    @property
    def rotation(self) -> Optional[Tuple[int, int, int]]: ...
    @property
    def has_rotation(self) -> bool: ...
    @property
    def gripper(self) -> int: ...
    @property
    def forward(self) -> int: ...
    @property
    def gripper_convention(self) -> str: ...
    def possible_classes(self, taxonomy: str) -> List[int]: ...
    def width(self, g: float) -> float: ...

class Guidance:
    """Primitive guidance settings for `Sampler.sample`; the defaults are the core's
    (see `Guidance.defaults()`)."""

    def __init__(
        self,
        *,
        eta: float = 0.05,
        eta_schedule: str = "constant",
        window: Tuple[float, float] = (0.0, 1.0),
        repeats: int = 1,
        clip_grad_norm: Optional[float] = None,
        normalize_grad: bool = False,
        dim_mask: Optional[Sequence[bool]] = None,
        track_loss_after: bool = True,
        step_rule: str = "raw",
        max_step: float = 0.05,
        max_halvings: int = 8,
        temperature: float = 0.5,
        taxonomy: str = "full",
        scores: str = "paper",
        thresholds: Optional[Tuple[float, float, float]] = None,
        layout: Optional[ActionLayout] = None,
        scale: Optional[Sequence[float]] = None,
        offset: Optional[Sequence[float]] = None,
    ) -> None: ...
    @staticmethod
    def defaults() -> dict[str, Any]:
        """Every constructor default, keyed by keyword name, from the core's
        `GuidanceConfig::default()` and `SoftConfig::default()` (None where the default
        is None)."""
    @property
    def eta(self) -> float: ...
    @property
    def temperature(self) -> float: ...
    @property
    def taxonomy(self) -> str: ...
    @property
    def scores(self) -> str: ...
    @property
    def n_classes(self) -> int: ...
    @property
    def thresholds(self) -> Optional[Tuple[float, float, float]]: ...
    def soft_distribution(self, chunk: F64, *, prev_width: F64) -> F64:
        """Soft distributions (B x H x C) of a B x H x A chunk in physical units under
        these settings."""
    def with_eta(self, eta: float) -> "Guidance": ...
    def with_normalizer(self, scale: Sequence[float], offset: Sequence[float]) -> "Guidance": ...

class Sampler:
    @staticmethod
    def defaults(kind: str) -> dict[str, Any]:
        """Every constructor default of `kind` ("ddpm", "ddim" or "flow_euler"), keyed by
        keyword name, from the core; ConfigError for another kind."""
    @staticmethod
    def ddpm(
        *,
        num_train_timesteps: int = 100,
        beta_schedule: str = "squaredcos_cap_v2",
        beta_start: float = 1e-4,
        beta_end: float = 0.02,
        prediction_type: str = "epsilon",
        clip_sample: bool = True,
        clip_sample_range: float = 1.0,
        num_inference_steps: int = 100,
    ) -> "Sampler": ...
    @staticmethod
    def ddim(
        *,
        num_train_timesteps: int = 100,
        beta_schedule: str = "squaredcos_cap_v2",
        beta_start: float = 1e-4,
        beta_end: float = 0.02,
        prediction_type: str = "epsilon",
        clip_sample: bool = True,
        clip_sample_range: float = 1.0,
        num_inference_steps: int = 10,
    ) -> "Sampler": ...
    @staticmethod
    def flow_euler(*, steps: int = 10, convention: str = "noise_at_zero") -> "Sampler": ...
    @property
    def kind(self) -> str: ...
    @property
    def n_steps(self) -> int: ...
    @property
    def times(self) -> list[float]: ...
    def sample(
        self,
        denoiser: Callable[[np.ndarray, float], np.ndarray],
        *,
        batch: int,
        horizon: int,
        action_dim: int,
        noise: Optional[F64] = None,
        seed: int = 0,
        guidance: Optional[Guidance] = None,
        target: Optional[F64] = None,
        prev_width: Optional[F64] = None,
        float32: bool = True,
    ) -> Tuple[F64, dict]: ...

def hard_labels(
    actions: F64,
    *,
    trans: float,
    rot: float,
    grip: float,
    layout: ActionLayout,
    taxonomy: str,
    prev_width: Optional[F64] = None,
) -> npt.NDArray[np.uint8]: ...
def soft_distribution(
    chunk: F64,
    *,
    prev_width: F64,
    temperature: float,
    layout: ActionLayout,
    taxonomy: str,
    scores: str,
    thresholds: Optional[Tuple[float, float, float]] = None,
) -> F64: ...
def guidance_loss_grad(
    chunk: F64,
    target: F64,
    *,
    prev_width: F64,
    temperature: float,
    layout: ActionLayout,
    taxonomy: str,
    scores: str,
    thresholds: Optional[Tuple[float, float, float]] = None,
) -> Tuple[F64, F64]: ...
def label_agreement(
    *,
    trans: float,
    rot: float,
    grip: float,
    layout: ActionLayout,
    taxonomy: str,
    scores: str,
    temperature: float,
    n: int = 20000,
    margin: float = 0.1,
    seed: int = 0,
) -> float: ...
def class_names(taxonomy: str) -> list[str]: ...
def absolute_to_delta(positions: F64, orientations: F64, *, quat_order: str = "xyzw") -> F64: ...
def delta_to_absolute(p0: F64, r0: F64, deltas: F64) -> Tuple[F64, F64]: ...
def write_tables(records: str, out_dir: str, primary: Optional[Sequence[str]] = None) -> str: ...
def parse_comparison(comparison: str) -> str:
    """The canonical form of `POLICY ARM vs BASE on SCOPE`; ConfigError otherwise."""
def default_primary() -> List[str]: ...
def paired_test(records: str, comparison: str) -> dict[str, Any]:
    """pairs, won, lost, p, discordance and mde of one comparison on a records file."""
def holm(p: Sequence[float]) -> List[float]: ...
def mcnemar_power(n: int, d: float, e: float, alpha: float = 0.05) -> float: ...
def minimum_detectable_effect(n: int, d: float, alpha: float = 0.05, power: float = 0.8) -> Optional[float]: ...
def pairs_needed(e: float, d: float, alpha: float = 0.05, power: float = 0.8, max_pairs: int = 100000) -> Optional[int]: ...
def loss_rise_warnings(records: str, fraction: float) -> list[str]:
    """One warning line per guided cell of the records file in which more than `fraction`
    of the updates raised the guidance loss (the guided_steps table's aggregation)."""
def check_record(line: str) -> None:
    """Checks one records line (a JSON object, no newline) against the core's schema;
    RecordsError naming the field when it does not match."""
def parse_records(text: str) -> list[str]:
    """The records of a JSON-lines text, each as its original line: a torn last line is
    dropped, a later record with the same key replaces an earlier one in its place, any
    other bad line raises RecordsError naming the line and the field."""
def wilson_interval(k: int, n: int) -> Tuple[float, float]: ...
def mcnemar_exact(b: int, c: int) -> float:
    """Exact two-sided McNemar p from the discordant counts; 1 when b + c = 0."""
def fisher_exact(k1: int, n1: int, k2: int, n2: int) -> float:
    """Two-sided Fisher exact p of k1/n1 vs k2/n2 (ties within a relative 1e-7, as R and
    SciPy); 1 without trials; ConfigError when k > n."""
def welch_z_p(a: Sequence[float], b: Sequence[float]) -> float:
    """Two-sided p of Welch's z-test on two means (normal approximation); 1 when either
    has fewer than 2 values; with both variances 0, 1 for equal means, else 0;
    NonFiniteError on NaN or infinity."""
def bootstrap_mean_ci(values: Sequence[float], n_boot: int = 2000, seed: int = 0) -> Tuple[float, float]:
    """Percentile bootstrap 95% interval of the mean ((nan, nan) when empty)."""

class NativePolicy:
    @staticmethod
    def load(path: str) -> "NativePolicy": ...
    def save(self, path: str) -> None: ...
    @property
    def kind(self) -> str: ...
    @property
    def horizon(self) -> int: ...
    @property
    def n_action_steps(self) -> int: ...
    @property
    def n_obs_steps(self) -> int: ...
    @property
    def obs_dim(self) -> int: ...
    @property
    def action_dim(self) -> int: ...
    @property
    def action_scale(self) -> list[float]: ...
    @property
    def action_offset(self) -> list[float]: ...
    @property
    def meta_json(self) -> str: ...
    def sample_chunk(
        self,
        obs: F64,
        instructions: Sequence[str],
        *,
        sampler: Optional[str] = None,
        steps: Optional[int] = None,
        seed: int = 0,
        noise: Optional[F64] = None,
        guidance: Optional[Guidance] = None,
        target: Optional[F64] = None,
        prev_width: Optional[F64] = None,
    ) -> Tuple[F64, dict]: ...

class LeRobotPolicy:
    """A LeRobot DiffusionPolicy from_pretrained folder (state inputs) run natively."""
    @staticmethod
    def load(path: str) -> "LeRobotPolicy": ...
    @property
    def horizon(self) -> int: ...
    @property
    def n_obs_steps(self) -> int: ...
    @property
    def n_action_steps(self) -> int: ...
    @property
    def action_dim(self) -> int: ...
    @property
    def obs_dims(self) -> Tuple[int, int]: ...
    @property
    def sampler(self) -> str: ...
    @property
    def steps(self) -> int: ...
    @property
    def n_params(self) -> int: ...
    @property
    def action_scale(self) -> list[float]: ...
    @property
    def action_offset(self) -> list[float]: ...
    def sample_chunk(
        self,
        obs: F64,
        *,
        sampler: Optional[str] = None,
        steps: Optional[int] = None,
        seed: int = 0,
        noise: Optional[F64] = None,
        guidance: Optional[Guidance] = None,
        target: Optional[F64] = None,
        prev_width: Optional[F64] = None,
    ) -> Tuple[F64, dict]: ...

class PANet:
    @staticmethod
    def load(path: str) -> "PANet": ...
    def save(self, path: str) -> None: ...
    @property
    def taxonomy(self) -> str: ...
    @property
    def class_names(self) -> list[str]: ...
    @property
    def horizon(self) -> int: ...
    @property
    def n_obs_steps(self) -> int: ...
    @property
    def obs_dim(self) -> int: ...
    @property
    def thresholds(self) -> Tuple[float, float, float]: ...
    @property
    def meta_json(self) -> str: ...
    def predict(self, obs: F64, instructions: Sequence[str]) -> F64: ...

def gemm_flops() -> int: ...
def training_route(wide_gemms: bool) -> str: ...
def demo_hash(obs: F64, actions: F64, episode_ends: Sequence[int], instructions: Sequence[str]) -> str: ...
def train_policy(
    obs: F64,
    actions: F64,
    episode_ends: Sequence[int],
    instructions: Sequence[str],
    *,
    kind: str,
    out: str,
    config: Optional[str] = None,
    steps: int = 3000,
    batch_size: int = 64,
    lr: float = 1e-3,
    seed: int = 0,
    f16: bool = True,
    log_every: int = 50,
    progress: Optional[Callable[[int, float], None]] = None,
    info: Optional[str] = None,
    state: Optional[str] = None,
    state_every: int = 0,
    snapshot_every: int = 0,
    snapshot_dir: Optional[str] = None,
    wide_gemms: bool = True,
) -> NativePolicy: ...
def train_panet(
    obs: F64,
    actions: F64,
    episode_ends: Sequence[int],
    instructions: Sequence[str],
    *,
    out: str,
    thresholds: Tuple[float, float, float],
    taxonomy: str = "full",
    config: Optional[str] = None,
    steps: int = 3000,
    batch_size: int = 128,
    lr: float = 5e-4,
    seed: int = 0,
    f16: bool = True,
    log_every: int = 50,
    holdout_every: int = 5,
    class_weight_power: float = 0.0,
    event_window: int = 0,
    progress: Optional[Callable[[int, float], None]] = None,
    info: Optional[str] = None,
    state: Optional[str] = None,
    state_every: int = 0,
    wide_gemms: bool = True,
) -> PANet: ...

class NativeStepper:
    """robosuite's OSC_POSE + Panda gripper control step run natively on an MjModel/MjData."""

    def __init__(
        self,
        model: Any,
        data: Any,
        *,
        qpos_index: Sequence[int],
        qvel_index: Sequence[int],
        arm_actuators: Sequence[int],
        gripper_actuators: Sequence[int],
        eef_site: int,
        base_site: int,
        kp: Sequence[float],
        kd: Sequence[float],
        input_min: Sequence[float],
        input_max: Sequence[float],
        output_min: Sequence[float],
        output_max: Sequence[float],
        nullspace_kp: float,
        gripper_signs: Sequence[float],
        gripper_speed: float,
    ) -> None: ...
    def set_action(
        self,
        action: Sequence[float],
        initial_joint: Sequence[float],
        gripper_action: Sequence[float],
        cached: Optional[Sequence[float]] = None,
    ) -> None: ...
    def substeps(self, n: int) -> None:
        """Runs ``n`` physics substeps. A MuJoCo error (``mju_error``) raises SimulationError
        ``"simulation: MuJoCo error: <MuJoCo's message>"``; the MjData then needs a reset."""
    def goal(self) -> Tuple[F64, F64]: ...
    def torques(self) -> F64: ...
    def gripper_action(self) -> F64: ...
    @property
    def mujoco_version(self) -> int: ...
