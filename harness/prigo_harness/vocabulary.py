"""The harness's vocabulary, defined once: suites, policies, arms, taxonomies, steppings,
primitive classes, the chain length and the default label thresholds.

Every other module imports these names instead of spelling them out. Values that the
Rust core also needs (the class names, the chain length, the guidance defaults) come
from the core, so the two languages cannot disagree.

Example:
    >>> from prigo_harness import vocabulary as V
    >>> V.SUITES[-1], V.CHAIN_LENGTH, V.arm_label("pg", "no_hybrid"), V.ARMS
    ('chains', 5, 'pg/no_hybrid', ('nopg', 'pg', 'oracle', 'placebo'))
    >>> V.CLASS_NAMES[3], V.DEFAULT_THRESHOLDS
    ('push', Thresholds(trans=0.1, rot=0.15, grip=0.5))
"""

from __future__ import annotations

from typing import NamedTuple, Sequence

from . import _core
from .errors import ConfigError
from .suite_kinds import CHAINS, LIBERO, METAWORLD

#: The four LIBERO-style suites (``suites/<name>.toml``). What each kind of suite is
#: (its env, oracle, layout, outcome) is :mod:`prigo_harness.suite_kinds`'s.
LIBERO_SUITES = LIBERO.suites
#: The CALVIN-like five-step chains (``suites/chains.toml`` and ``suites/chains.json``).
CHAIN_SUITE = CHAINS.suites[0]
SUITES = (*LIBERO_SUITES, CHAIN_SUITE)
#: Meta-World's MT10 and MT50 (``suites/metaworld_*.toml``): Meta-World's own scenes,
#: scripted policies and success signal, 4-D actions without rotation. Not in the
#: default run (``SUITES``); ``run --suites metaworld_mt10`` names them.
METAWORLD_SUITES = METAWORLD.suites
#: Every suite an env can be made of.
ALL_SUITES = (*SUITES, *METAWORLD_SUITES)
#: Subtasks per chain (owned by the core's record schema).
CHAIN_LENGTH: int = int(_core.CHAIN_LENGTH)
#: The chains of ``suites/chains.json`` (2000) by role: a run evaluates the first
#: ``n_chains`` of these 1000 (CALVIN evaluates 1000 chains) ...
EVALUATION_CHAINS = range(0, 1000)
#: ... ``build-reference`` selects the chains' checkpoints on these, rolled out whole from
#: the calibration init states (a run evaluating one with a checkpoint selected on it is
#: refused: ``run/training_states.py``), and the demos take theirs from the file's end.
SELECTION_CHAINS = range(1000, 1050)
#: Scene variants: the nominal one and the distribution-shifted one.
VARIANTS = ("nominal", "shifted")
DEFAULT_VARIANT = "nominal"

#: The reference policies: a diffusion policy (DDPM-10 by default) and a flow policy.
POLICIES = ("dp", "fp")
#: Arms of a paired run (owned by the core's record schema): without guidance, guided by
#: PANet, guided by the oracle target (the scripted expert's intended primitive, looked
#: ahead in the simulator), and guided toward a primitive drawn at random per chunk (the
#: placebo: the same nudge, no primitive; ``policies/placebo.py``).
ARMS: tuple[str, ...] = tuple(_core.ARMS)
GUIDED_ARMS = ARMS[1:]
#: The guided arms whose target is not PANet's: PANet still predicts on their states, so
#: their records carry its argmax beside the target's class.
FIXED_TARGET_ARMS = ("oracle", "placebo")
#: The arms a profile runs unless told otherwise (the paper's pair).
DEFAULT_ARMS = ("nopg", "pg")
#: The tables' primary comparisons unless a run names its own (owned by the core's
#: ``report/family.rs``): FP guided by PANet against unguided FP on the LIBERO average
#: (Table 1) and on the chains (Table 3). Every other comparison of a table is one family.
DEFAULT_PRIMARY: tuple[str, ...] = tuple(_core.default_primary())
#: Primitive taxonomies: the paper's eight classes and the two ablations (Table 6).
TAXONOMIES = ("full", "no_push_pull", "no_hybrid")
ABLATION_TAXONOMIES = TAXONOMIES[1:]
#: The eight primitive classes of the full taxonomy, by id (Eq. 2).
CLASS_NAMES: tuple[str, ...] = tuple(_core.class_names("full"))

#: Which action the demos' hard labels (and so the PANets) come from: the expert's
#: intended action, before its exploration noise (the default), or the executed one.
LABEL_SOURCES = ("intended", "executed")
#: The demo file's dataset of each label source (``data/demo_<k>/<key>``).
LABEL_SOURCE_KEYS = {"intended": "intended_actions", "executed": "actions"}
#: What ``panet-dagger`` stores as each step's intended action (the PANet's target): ``chunk``
#: (the default) the look-ahead action of the chunk's most frequent oracle class at every
#: step of the chunk, the one class a PANet of one prediction per chunk is scored best with;
#: ``position`` the look-ahead's action at the step's own position.
PANET_DAGGER_TARGETS = ("chunk", "position")
#: What ``build-reference``'s PANets learn of ``panet-dagger``'s episodes (``--panet-data``),
#: the first the default: ``oracle`` (those episodes alone: the target online accuracy
#: scores, on the states the guided policies visit) or ``all`` (the demos and the policies'
#: DAgger rounds beside them). libero_goal, calibration states: 72.6% online against 67.6%
#: (results/panet/panet_dagger_libero_goal.md).
PANET_DATA = ("oracle", "all")

#: Physics stepping of the envs: the control step in the Rust core or robosuite's own
#: Python controller; ``auto`` (envs only) picks native wherever it is supported.
STEPPINGS = ("native", "robosuite")
#: How the reference DP samples -> (the core's sampler, denoising steps): DDPM on 10 of its
#: 100 training timesteps (the default), DDIM-10 (the default before 2026-12-21, and what
#: a manifest without ``dp_sampler`` ran) or DDPM-100 (its training schedule, 10x the
#: network calls). Why DDPM-10: on the calibration states 50-59 it recovers DDPM-100's
#: success at DDIM-10's cost (libero_object 73 / 74 / 61 of 100 for DDPM-10 / DDPM-100 /
#: DDIM-10; docs/reference_policies.md has every suite); the injected noise, not the step
#: count, is what DDIM-10 lacks (DDIM-25 64, DDIM-50 67).
DP_SAMPLERS = {"ddpm10": ("ddpm", 10), "ddim": ("ddim", 10), "ddpm": ("ddpm", 100)}
DEFAULT_DP_SAMPLER = "ddpm10"
#: The policy kinds a guidance profile has a ``[guidance.KIND]`` table for: a reference
#: policy's name, except that the DP sampled by DDPM-100 is its own kind (ten times the
#: guided updates of a 10-step sampler per chunk, so its own step bound).
GUIDANCE_KINDS = ("dp", "dp_ddpm", "fp")
ENV_STEPPINGS = ("auto", *STEPPINGS)
DEFAULT_STEPPING = "native"

#: The cameras a run may render into the observations -> robosuite's names (LIBERO's
#: two views); each image's observation key is robosuite's ``<name>_image``.
CAMERAS = {"agentview": "agentview", "wrist": "robot0_eye_in_hand"}


def camera_key(camera: str) -> str:
    """The observation key of a camera's image (``agentview`` -> ``agentview_image``)."""
    return f"{CAMERAS[camera]}_image"


#: Where episodes run.
EXECUTORS = ("serial", "process", "ray")

#: A gripper width of 1: every episode starts with the gripper open (command -1).
OPEN_WIDTH = 1.0


class Thresholds(NamedTuple):
    """Hard-label thresholds (Eq. 2) in normalized action units."""

    trans: float
    rot: float
    grip: float


#: From the measured expert actions (results/primitive_histograms.md): holding phases
#: move < 0.05 (0.09 with the demos' noise), moving phases >= 0.3; wrist corrections
#: ~0.09, deliberate turns ~0.5; gripper commands switch by a width change of 1.
DEFAULT_THRESHOLDS = Thresholds(trans=0.1, rot=0.15, grip=0.5)


def arm_label(arm: str, taxonomy: str) -> str:
    """The label of an arm in tables and progress bars: ``nopg`` or ``pg/<taxonomy>``."""
    return arm if arm == "nopg" else f"{arm}/{taxonomy}"


def dp_sampler_steps(name: str) -> tuple[str, int]:
    """The core's (sampler, denoising steps) of a :data:`DP_SAMPLERS` name; ConfigError for
    another name (the one check, for the run config and for ``make_policy`` alike).

    >>> dp_sampler_steps("ddpm10"), dp_sampler_steps("ddim")
    (('ddpm', 10), ('ddim', 10))
    """
    if name not in DP_SAMPLERS:
        raise ConfigError(f"unknown dp_sampler {name!r}; valid: {', '.join(DP_SAMPLERS)}")
    return DP_SAMPLERS[name]


def guidance_kind(policy: str, dp_sampler: str = DEFAULT_DP_SAMPLER) -> str:
    """The guidance-profile table of ``policy``: ``dp_ddpm`` for the reference DP sampled
    by DDPM-100, else the policy's own name (served policies included).

    >>> guidance_kind("dp", "ddpm"), guidance_kind("dp"), guidance_kind("dp", "ddim"), guidance_kind("fp", "ddpm")
    ('dp_ddpm', 'dp', 'dp', 'fp')
    """
    return "dp_ddpm" if policy == "dp" and dp_sampler == "ddpm" else policy


def check_names(what: str, values: Sequence[str], valid: Sequence[str]) -> tuple[str, ...]:
    """``values`` as a tuple if non-empty and all in ``valid``, else a ConfigError naming both."""
    bad = [v for v in values if v not in valid]
    if bad or not values:
        raise ConfigError(f"unknown {what} {bad or list(values)!r}; valid: {', '.join(valid)}")
    return tuple(values)
