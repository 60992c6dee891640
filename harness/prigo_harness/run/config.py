"""The typed run configuration: what a benchmark run measures (:class:`RunConfig`, with
its :class:`GuidanceSettings`) and how it executes (:class:`Runtime`).

A config is built once — :func:`load` reads a profile of ``suites/profiles.toml`` and
applies the command line's overrides — and validated once, in ``__post_init__``: every
value is type-checked where it enters (a TOML value or a ``--guidance KEY=VALUE``
string), names are checked against :mod:`prigo_harness.vocabulary`, counts against the
suites, and the guidance settings by building the core's ``Guidance`` from them. The
measured part is serialised into the run's manifest and hashed; the runtime part is
recorded beside it, unhashed.

Defaults exist once: the guidance defaults are the core's (``Guidance.defaults()``),
everything else is a field default here; a profile lists only what differs.

Example:
    >>> from prigo_harness.run.config import load
    >>> cfg = load("quick", suites=("libero_goal",), policies=("fp",))
    >>> cfg.n_init_states, cfg.guidance.eta, cfg.stepping
    (1, 0.05, 'native')
    >>> load("quick", guidance={"eta": "abc"})
    Traceback (most recent call last):
    ...
    prigo_harness.errors.ConfigError: guidance.eta must be a number, got 'abc'
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Dict, Mapping, Optional, Tuple, Union

from .. import _core, method
from ..envs.spec import load_suite, suites_dir
from ..envs.cameras import DEFAULT_IMAGE_SIZE, check_cameras
from ..suite_kinds import kind_of
from ..errors import ConfigError, PriGoError
from .coerce import _check_types, build, coerce
from .guidance_profile import read_guidance_profile
from .later_fields import without_later_defaults
from ..vocabulary import (
    ABLATION_TAXONOMIES, ARMS, DEFAULT_DP_SAMPLER, DEFAULT_VARIANT, VARIANTS, DEFAULT_ARMS, DEFAULT_STEPPING, GUIDED_ARMS, DEFAULT_THRESHOLDS, EXECUTORS, POLICIES, STEPPINGS,
    ALL_SUITES, DEFAULT_PRIMARY, EVALUATION_CHAINS, GUIDANCE_KINDS, SUITES, Thresholds, check_names, dp_sampler_steps, guidance_kind,
)

#: The core's guidance defaults, the only ones (the binding's signature equals them).
_G = _core.Guidance.defaults()
@dataclass(frozen=True)
class GuidanceSettings:
    """PriGo's guided update (paper Eq. primdf / primfp): the ``[guidance]`` table of a
    profile and ``run --guidance KEY=VALUE``."""

    eta: float = _G["eta"]
    """Guidance strength: after each denoising step the sample moves by -eta * grad L."""
    eta_schedule: str = _G["eta_schedule"]
    """``constant``, or ``noise_level`` (eta scaled by the step's noise level)."""
    temperature: float = _G["temperature"]
    """Softmax temperature of the soft classification (Def. 3.2)."""
    scores: str = _G["scores"]
    """``paper`` (Def. 3.2 exactly) or ``calibrated`` (Eq. 2 margins in threshold units)."""
    window: Tuple[float, float] = tuple(_G["window"])
    """Fraction of the denoising trajectory (start, end) in which guidance acts."""
    repeats: int = _G["repeats"]
    """Guided updates per denoising step."""
    clip_grad_norm: Optional[float] = _G["clip_grad_norm"]
    """Clip each update's gradient to this norm (None: no clipping)."""
    normalize_grad: bool = _G["normalize_grad"]
    """Divide the gradient by its norm (the step length is then eta)."""
    step_rule: str = _G["step_rule"]
    """``raw`` (the paper's eta * grad), ``bounded`` (no action moves by more than
    ``max_step``) or ``backtracking`` (the bounded step, halved until the loss at the clean
    estimate falls by Armijo's condition, else rejected: the loss never rises)."""
    max_step: float = _G["max_step"]
    """Bounded / backtracking: the most one action may move per update, physical units."""
    max_halvings: int = _G["max_halvings"]
    """Backtracking: halvings tried before a step is rejected."""

    def build(self, taxonomy: str, thresholds: Thresholds = DEFAULT_THRESHOLDS, layout: str = "libero") -> method.Guidance:
        """The core's ``Guidance`` for one taxonomy; ``thresholds`` (the PANet's) feed the
        calibrated scores; ``layout`` is the suite's action layout preset (``metaworld``)."""
        kwargs = dataclasses.asdict(self)
        kwargs["window"] = tuple(self.window)
        thr = tuple(thresholds) if self.scores == "calibrated" else None
        lay = None if layout == "libero" else method.ActionLayout.preset(layout)
        return method.Guidance(taxonomy=taxonomy, thresholds=thr, layout=lay, **kwargs)


@dataclass(frozen=True)
class PolicyGuidance:
    """One policy's own guidance settings (a guidance profile's ``[guidance.NAME]``
    table, e.g. written by ``calibrate``): they replace ``RunConfig.guidance`` for that
    policy's guided arms."""

    policy: str
    """The policy they apply to (a name of ``RunConfig.policies``)."""
    guidance: GuidanceSettings = field(default_factory=GuidanceSettings)
    """Its settings."""


@dataclass(frozen=True)
class RunConfig:
    """What a run measures: hashed into the manifest; two runs of one hash pair up."""

    profile: str = "quick"
    """The profile of ``suites/profiles.toml`` it started from (quick, full, nightly)."""
    suites: Tuple[str, ...] = SUITES
    """Suites to run (``chains`` runs chains instead of tasks)."""
    tasks: Union[Tuple[int, ...], str] = "all"
    """``all`` or task indices (the same indices in every suite)."""
    n_init_states: int = 1
    """Init states per task: indices first_init_state .. first_init_state + n - 1 (the
    evaluation protocol uses 0..49)."""
    first_init_state: int = 0
    """The first init-state index. 0: the evaluation states; a suite's calibration states
    follow them (``SuiteSpec.calibration_init_states``: 50..59), which ``calibrate`` uses
    and no evaluation does. A run's states lie all in one of the two ranges. Left out of
    the manifest's config (and hash) at 0, so earlier runs keep their hash."""
    dp_sampler: str = DEFAULT_DP_SAMPLER
    """How the reference DP samples (``vocabulary.DP_SAMPLERS``): ``ddpm10`` (DDPM on 10
    of its training timesteps), ``ddim`` (DDIM-10) or ``ddpm`` (DDPM-100, its training
    schedule). Left out of the manifest's config (and hash) at ``ddim``, the default before
    the field's default became ``ddpm10``, so a manifest without it ran DDIM-10."""
    variant: str = DEFAULT_VARIANT
    """Scene variant of every LIBERO-style suite and chain: ``nominal``, or ``shifted``
    (placements outside the nominal region, extra distractors, observation noise: the
    paper's distribution shift; ``suites/*.toml``'s ``[shifted]`` tables). Meta-World has
    only ``nominal``. Left out of the manifest's config (and hash) at ``nominal``."""
    n_chains: int = 5
    """Chains per arm: the first n of ``suites/chains.json``."""
    policies: Tuple[str, ...] = POLICIES
    """Reference policies to run."""
    arms: Tuple[str, ...] = DEFAULT_ARMS
    """``nopg`` (unguided), ``pg`` (guided by PANet), ``oracle`` (guided by the
    expert's intended primitive: the bound a perfect PANet would give) and ``placebo``
    (guided toward a primitive drawn at random per chunk, with pg's settings: the
    control that says whether the primitive or the nudge moved the outcome)."""
    ablation: bool = False
    """Add the guided arms with each ablated taxonomy (w/o push/pull, w/o hybrid)."""
    seeds: Tuple[int, ...] = (0,)
    """Run seeds; each episode's env and noise seed mixes its seed with its identity."""
    n_action_steps: int = 8
    """Actions executed per sampled chunk."""
    stepping: str = DEFAULT_STEPPING
    """Env physics: ``native`` (the control step in the Rust core) or ``robosuite``."""
    step_budget: Optional[int] = None
    """Override every suite's step budget (smoke runs); None keeps the suites' own."""
    guidance: GuidanceSettings = field(default_factory=GuidanceSettings)
    """The guided update's settings (every guided arm of a policy without its own)."""
    policy_guidance: Tuple[PolicyGuidance, ...] = ()
    """Per-policy settings (``run --guidance-profile FILE``) replacing ``guidance`` for
    those policies; hashed, and left out of the manifest's config when empty."""
    oracle_smoothing: float = 0.05
    """The oracle target: one-hot on the expert's primitive, smoothed by this epsilon
    (the placebo's one-hot on its drawn class too, so the two targets differ only in
    their class)."""
    oracle_flip: float = 0.0
    """Probability per chunk position that the oracle's class is replaced by another,
    uniformly: the oracle's accuracy as a knob (1 - flip)."""
    cameras: Tuple[str, ...] = ()
    """Cameras rendered into every observation (``agentview``, ``wrist``; ``run --cameras``):
    robosuite's ``agentview_image`` and ``robot0_eye_in_hand_image`` in LeRobot's LIBERO
    convention (``envs/cameras.py``), for policies that see. Empty: state only, nothing
    rendered. Hashed; left out of the manifest's config when empty."""
    image_size: int = DEFAULT_IMAGE_SIZE
    """Height and width of the camera images, pixels (``run --image-size``)."""
    primary: Tuple[str, ...] = DEFAULT_PRIMARY
    """The tables' primary comparisons, named before the run (``POLICY ARM vs BASE on
    SCOPE``, e.g. ``fp pg vs nopg on average``; ``run --primary``): each table tests its
    own at level 0.05, and every other comparison of the table is one family with
    Holm-adjusted p-values. Written in the manifest (``primary``); hashed, and left out
    of the manifest's config at the paper's default."""
    servers: Tuple[str, ...] = ()
    """``NAME=ADDRESS`` of each policy outside the reference checkpoints (``--policies
    NAME=ADDRESS`` adds one; :mod:`prigo_harness.policies.external`): ``lerobot:DIR`` a
    LeRobot DiffusionPolicy checkpoint run natively in-process, ``ws://HOST:PORT`` a
    policy served by ``serve``, ``lerobot-server:DIR`` a local server that ``run`` starts
    and stops for that checkpoint; ``policies`` may then name it. Recorded, not hashed: a
    server may move between a run and its resume; the manifest records and ``--resume``
    checks the policy's identity instead."""

    def __post_init__(self) -> None:
        _check_types(self, "")
        check_names("suites", self.suites, ALL_SUITES)
        remote = self.server_map
        clash = sorted(set(remote) & set(POLICIES))
        if clash:
            raise ConfigError(f"served policies cannot be named like the reference ones: {clash}")
        check_names("policies", self.policies, (*POLICIES, *remote))
        check_names("arms", self.arms, ARMS)
        if self.stepping not in STEPPINGS:
            raise ConfigError(f"unknown stepping {self.stepping!r}; valid: {', '.join(STEPPINGS)}")
        _at_least("n_init_states", self.n_init_states, 1)
        _at_least("first_init_state", self.first_init_state, 0)
        dp_sampler_steps(self.dp_sampler)
        if self.variant not in VARIANTS:
            raise ConfigError(f"unknown variant {self.variant!r}; valid: {', '.join(VARIANTS)}")
        for suite in self.suites:
            if self.variant not in kind_of(suite).variants:
                raise ConfigError(f"variant {self.variant!r}: {suite} has only {', '.join(kind_of(suite).variants)}")
        _at_least("n_chains", self.n_chains, 0)
        if self.n_chains > len(EVALUATION_CHAINS):
            raise ConfigError(f"n_chains must be at most {len(EVALUATION_CHAINS)} (the evaluation chains of "
                              f"suites/chains.json; the others select checkpoints or are demos), got {self.n_chains}")
        _at_least("n_action_steps", self.n_action_steps, 1)
        if not 0.0 <= self.oracle_smoothing < 1.0:
            raise ConfigError(f"oracle_smoothing must be in [0, 1), got {self.oracle_smoothing}")
        if not 0.0 <= self.oracle_flip <= 1.0:
            raise ConfigError(f"oracle_flip must be in [0, 1], got {self.oracle_flip}")
        if self.step_budget is not None:
            _at_least("step_budget", self.step_budget, 1)
        check_cameras(self.cameras, self.image_size)
        for suite in self.suites if self.cameras else ():
            try:
                check_cameras(self.cameras, self.image_size, suite)
            except ConfigError as e:
                raise ConfigError(f"cameras: {e}") from None
        try:  # canonical, so one comparison written two ways hashes once
            object.__setattr__(self, "primary", tuple(_core.parse_comparison(c) for c in self.primary))
        except PriGoError as e:
            raise ConfigError(f"primary: {e}") from None
        if not self.seeds or any(s < 0 for s in self.seeds):
            raise ConfigError(f"seeds must be non-negative integers, got {list(self.seeds)!r}")
        if isinstance(self.tasks, str) and self.tasks != "all":
            raise ConfigError(f"tasks must be 'all' or a list of task indices, got {self.tasks!r}")
        for suite in self.suites:
            if not kind_of(suite).chained:
                _check_suite(suite, self)
        named = [pg.policy for pg in self.policy_guidance]
        if len(set(named)) != len(named) or not set(named) <= set(self.policies):
            raise ConfigError(f"policy_guidance: one entry per policy of the run ({', '.join(self.policies)}), got {named}")
        for taxonomy in self.taxonomies:
            for name, settings in (("guidance", self.guidance), *((f"guidance.{pg.policy}", pg.guidance) for pg in self.policy_guidance)):
                try:
                    settings.build(taxonomy)
                except PriGoError as e:
                    raise ConfigError(f"{name}: {e}") from None

    def guidance_for(self, policy: str) -> GuidanceSettings:
        """The guidance settings of ``policy``'s guided arms."""
        for pg in self.policy_guidance:
            if pg.policy == policy:
                return pg.guidance
        return self.guidance

    def guidance_in_effect(self) -> Dict[str, GuidanceSettings]:
        """What each policy's guided arms run (its guidance profile's table, else
        ``guidance``); empty without a guided arm. ``guidance`` itself reaches no arm
        when every policy has its own: the manifest and the run's header show these."""
        return {p: self.guidance_for(p) for p in self.policies} if self.taxonomies else {}

    @property
    def init_states(self) -> range:
        """The init-state indices of every task."""
        return range(self.first_init_state, self.first_init_state + self.n_init_states)

    @property
    def server_map(self) -> Dict[str, str]:
        """Addressed policy name -> its address, from ``servers``."""
        from ..policies.external import SCHEMES

        out: Dict[str, str] = {}
        for entry in self.servers:
            name, sep, url = entry.partition("=")
            if not sep or not name or not url.startswith(SCHEMES) or name in out:
                raise ConfigError(f"servers: expected distinct NAME=lerobot:DIR, NAME=ws://HOST:PORT or NAME=lerobot-server:DIR "
                                  f"entries, got {entry!r}")
            out[name] = url
        return out

    @property
    def taxonomies(self) -> Tuple[str, ...]:
        """Taxonomies of the guided arms (empty without one); each needs its PANet (the
        oracle and placebo arms' records carry PANet's prediction beside their target's)."""
        if not any(a in GUIDED_ARMS for a in self.arms):
            return ()
        return ("full", *ABLATION_TAXONOMIES) if self.ablation else ("full",)

    def arm_pairs(self) -> Tuple[Tuple[str, str], ...]:
        """(arm, taxonomy) of every arm of an episode, in record order."""
        out = [(a, "full") for a in self.arms]
        if self.ablation:
            out += [(a, t) for a in GUIDED_ARMS if a in self.arms for t in ABLATION_TAXONOMIES]
        return tuple(out)

    def to_dict(self) -> Dict[str, Any]:
        """JSON-ready (tuples as lists): the manifest's ``config``, without the fields added
        later at their defaults (:func:`without_later_defaults`)."""
        return without_later_defaults(dataclasses.asdict(self))

    def hash(self) -> str:
        """sha256 of the canonical JSON of :meth:`to_dict` without ``servers`` (16 hex digits)."""
        measured = {k: v for k, v in self.to_dict().items() if k != "servers"}
        return hashlib.sha256(json.dumps(measured, sort_keys=True).encode()).hexdigest()[:16]


@dataclass(frozen=True)
class Runtime:
    """How a run executes: recorded in the manifest, not hashed (results do not depend
    on it: the records of 1 and of 8 workers are identical)."""

    workers: int = 2
    """Worker processes (or Ray actors)."""
    executor: str = "process"
    """``serial`` (this process), ``process`` (a spawned pool) or ``ray``."""
    address: Optional[str] = None
    """Ray cluster head HOST:PORT (``ray`` only; None starts a local instance)."""
    connect_timeout_s: float = 30.0
    """Seconds to wait for the Ray cluster to answer."""
    checkpoints: Optional[str] = None
    """Checkpoint folder (None: the shipped ``checkpoints/``)."""
    video: int = 0
    """Paired videos per cell (suite x policy x guided arm), rendered after the run by
    replaying its first N pairs (:mod:`prigo_harness.report.replay`); 0: none, and no
    renderer is created. The records do not depend on it."""
    allow_training_states: bool = False
    """Run even where a checkpoint learned from an init state (or chain) the run
    evaluates; the manifest then names every overlap (:mod:`prigo_harness.run.training_states`)."""
    warn_loss_rises: float = 0.1
    """Warn after the run when more than this fraction of a cell's guided updates raised
    the guidance loss (the step overshot; ``--guidance step_rule=backtracking`` cannot)."""

    def __post_init__(self) -> None:
        _check_types(self, "")
        _at_least("workers", self.workers, 1)
        _at_least("video", self.video, 0)
        if not 0.0 <= self.warn_loss_rises <= 1.0:
            raise ConfigError(f"warn_loss_rises must be in [0, 1], got {self.warn_loss_rises}")
        if self.executor not in EXECUTORS:
            raise ConfigError(f"unknown executor {self.executor!r}; valid: {', '.join(EXECUTORS)}")
        if self.address is not None and self.executor != "ray":
            raise ConfigError("--address is the Ray cluster's; it needs --executor ray")
        if not self.connect_timeout_s > 0:
            raise ConfigError(f"connect_timeout_s must be > 0, got {self.connect_timeout_s}")


# ------------------------------------------------------------------ building
def profiles_path() -> Path:
    return suites_dir() / "profiles.toml"


def load_profiles() -> Dict[str, Any]:
    with open(profiles_path(), "rb") as f:
        return tomllib.load(f)


def load(profile: str = "quick", guidance: Optional[Mapping[str, Any]] = None, guidance_profile: Optional[str] = None,
         **overrides: Any) -> RunConfig:
    """The profile's config with ``overrides`` (RunConfig field names; None values are
    ignored) and single ``guidance`` settings on top of the profile's, validated.
    ``guidance_profile`` (a TOML file, :func:`read_guidance_profile`; default: the one
    ``profiles.toml`` names, relative to ``suites/``) gives policies of the run their own
    settings: the profile's guidance, then the file's table of that policy's kind
    (:func:`~prigo_harness.vocabulary.guidance_kind`: ``dp_ddpm`` for DP with
    ``dp_sampler="ddpm"``, DDPM-100), then ``guidance`` (the command line's, which wins everywhere)."""
    raw = load_profiles()
    profiles = raw.get("profiles", {})
    if profile not in profiles:
        raise ConfigError(f"unknown profile {profile!r}; valid: {', '.join(profiles)}")
    values = dict(profiles[profile])
    g = dict(raw.get("guidance", {}))
    g.update(values.pop("guidance", {}))
    # profiles.toml may name a guidance profile (top level or per profile; a path relative
    # to suites/): the calibrated per-policy defaults. --guidance-profile replaces it.
    shipped = values.pop("guidance_profile", raw.get("guidance_profile"))
    if guidance_profile is None and shipped:
        guidance_profile = str(suites_dir() / coerce(str, shipped, "guidance_profile"))
    per_policy = read_guidance_profile(guidance_profile) if guidance_profile else {}
    base = dict(g)
    g.update(guidance or {})
    values.update({k: v for k, v in overrides.items() if v is not None})
    values["profile"] = profile
    if "policies" in values:  # NAME=URL entries name a served policy and its server
        entries = coerce(Tuple[str, ...], values["policies"], "policies")
        values["policies"] = tuple(e.partition("=")[0] for e in entries)
        values["servers"] = (*coerce(Tuple[str, ...], values.get("servers", ()), "servers"), *(e for e in entries if "=" in e))
    values["guidance"] = build(GuidanceSettings, g, "guidance.")
    policies = coerce(Tuple[str, ...], values.get("policies", POLICIES), "policies")
    unknown = sorted(set(per_policy) - set(policies) - set(GUIDANCE_KINDS))
    if unknown:
        raise ConfigError(f"guidance profile {guidance_profile}: unknown policies {unknown}; this run's: {', '.join(policies)}")
    # Each policy's table is its kind's (dp sampled by DDPM-100: dp_ddpm); a DDPM-100 run whose
    # profile has no dp_ddpm table falls back to dp's, the closest calibrated settings.
    sampler = coerce(str, values.get("dp_sampler", DEFAULT_DP_SAMPLER), "dp_sampler")
    tables = {p: per_policy.get(guidance_kind(p, sampler), per_policy.get(p)) for p in policies}
    values["policy_guidance"] = tuple(
        PolicyGuidance(p, build(GuidanceSettings, {**base, **t, **(guidance or {})}, f"guidance.{guidance_kind(p, sampler)}."))
        for p, t in tables.items() if t is not None
    )
    return build(RunConfig, values, "")


def _at_least(name: str, value: int, low: int) -> None:
    if value < low:
        raise ConfigError(f"{name} must be an integer >= {low}, got {value!r}")


def _check_suite(suite: str, cfg: RunConfig) -> None:
    spec = load_suite(suite)
    first, last = cfg.first_init_state, cfg.first_init_state + cfg.n_init_states - 1
    if first < spec.num_init_states and last >= spec.num_init_states:
        if first == 0:
            raise ConfigError(f"{suite} has {spec.num_init_states} init states, asked for {cfg.n_init_states}")
        raise ConfigError(f"init states {first}..{last} of {suite} mix evaluation (0..{spec.num_init_states - 1}) "
                          f"and calibration states; a run uses one range")
    if last >= spec.total_init_states:
        raise ConfigError(f"{suite} has init states 0..{spec.total_init_states - 1} ({spec.num_init_states} for evaluation, "
                          f"{spec.calibration_init_states} for calibration), asked for {first}..{last}")
    if cfg.tasks != "all":
        bad = [t for t in cfg.tasks if not 0 <= t < len(spec.tasks)]
        if bad:
            raise ConfigError(f"{suite} has tasks 0..{len(spec.tasks) - 1}, asked for {bad}")


__all__ = ["GuidanceSettings", "PolicyGuidance", "RunConfig", "Runtime", "load", "build", "coerce", "read_guidance_profile"]
