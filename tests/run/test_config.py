"""The typed run configuration: built once, validated once, hashed; defaults exist once."""

import dataclasses
import pickle
from pathlib import Path

import pytest

from prigo_harness import vocabulary
from prigo_harness.errors import ConfigError
from prigo_harness.run.config import GuidanceSettings, RunConfig, Runtime, build, load
from prigo_harness.run.episodes import episode_keys


def test_profiles_list_only_what_differs_from_the_field_defaults():
    quick, full, nightly = load("quick"), load("full"), load("nightly")
    assert (quick.n_init_states, quick.n_chains, quick.ablation) == (1, 5, False)
    assert (full.n_init_states, full.n_chains) == (50, 1000)
    assert (nightly.n_init_states, nightly.n_chains, nightly.ablation) == (10, 100, True)
    assert quick.suites == vocabulary.SUITES and quick.policies == vocabulary.POLICIES and quick.arms == vocabulary.DEFAULT_ARMS
    assert nightly.taxonomies == vocabulary.TAXONOMIES and quick.taxonomies == ("full",)


def test_guidance_defaults_are_the_cores_and_the_papers():
    # The core's defaults, as the docs state them: the paper's raw step at eta 0.05,
    # temperature 0.5, paper scores, the whole denoising window.
    want = {"eta": 0.05, "eta_schedule": "constant", "temperature": 0.5, "scores": "paper", "window": (0.0, 1.0),
            "repeats": 1, "clip_grad_norm": None, "normalize_grad": False, "step_rule": "raw", "max_step": 0.05,
            "max_halvings": 8}
    assert dataclasses.asdict(GuidanceSettings()) | {"window": tuple(GuidanceSettings().window)} == want
    built = GuidanceSettings().build("full")
    assert (built.eta, built.temperature, built.scores) == (0.05, 0.5, "paper")


def test_the_manifest_form_rebuilds_the_same_config_and_hash():
    cfg = load("quick", suites="libero_goal,chains", tasks="0,3", guidance={"eta": "0.5", "window": "[0.2, 1.0]"})
    again = build(RunConfig, {**cfg.to_dict(), "guidance": cfg.to_dict()["guidance"]}, "")
    assert again == cfg and again.hash() == cfg.hash()
    assert cfg.tasks == (0, 3) and cfg.guidance.window == (0.2, 1.0) and cfg.guidance.eta == 0.5
    assert pickle.loads(pickle.dumps(cfg)) == cfg  # spawned workers receive it pickled


def test_what_is_measured_changes_the_hash_and_the_runtime_does_not():
    base = load("quick")
    assert load("quick", stepping="robosuite").hash() != base.hash()
    assert load("quick", guidance={"eta": 0.06}).hash() != base.hash()
    assert load("quick").hash() == base.hash()
    assert "workers" not in base.to_dict() and Runtime(workers=8).workers == 8


@pytest.mark.parametrize("kwargs, message", [
    ({"suites": ("libero_nope",)}, "unknown suites ['libero_nope']"),
    ({"n_init_states": 51}, "libero_spatial has 50 init states, asked for 51"),
    ({"n_chains": -1}, "n_chains must be an integer >= 0"),
    ({"n_chains": 1001}, "n_chains must be at most 1000"),
    ({"n_action_steps": 1.5}, "n_action_steps must be an integer, got 1.5"),
    ({"ablation": "maybe"}, "ablation must be true or false"),
    ({"tasks": "some"}, "tasks must be 'all'"),
    ({"guidance": {"scores": "fancy"}}, "guidance"),
    ({"guidance": {"eta": float("inf")}}, "guidance.eta must be finite"),
    ({"bogus": 1}, "unknown config keys ['bogus']"),
])
def test_bad_values_are_config_errors_naming_the_field(kwargs, message):
    g = kwargs.pop("guidance", None)
    with pytest.raises(ConfigError, match=None) as e:
        load("quick", guidance=g, **kwargs)
    assert message in str(e.value), str(e.value)


def test_direct_construction_is_checked_too():
    with pytest.raises(ConfigError, match="n_init_states must be an integer"):
        RunConfig(n_init_states="two")
    with pytest.raises(ConfigError, match="unknown executor"):
        Runtime(executor="slurm")
    with pytest.raises(ConfigError, match="needs --executor ray"):
        Runtime(address="127.0.0.1:6379")


def test_episode_keys_pair_the_arms():
    cfg = load("nightly", suites=("libero_goal", "chains"), n_init_states=2, n_chains=3, policies=("fp",))
    keys = episode_keys(cfg)
    assert len(keys) == (10 * 2 + 3) * 4  # nopg, pg/full and the two ablation arms
    twins = [k for k in keys if (k.suite, k.task, k.init_state, k.chain) == ("libero_goal", 4, 1, None)]
    assert [vocabulary.arm_label(k.arm, k.taxonomy) for k in twins] == ["nopg", "pg/full", "pg/no_push_pull", "pg/no_hybrid"]
    assert len({k.env_seed for k in twins}) == 1
    assert len({k.env_seed for k in keys}) == 10 * 2 + 3


def test_dp_sampler_reaches_the_workers_policy_and_keeps_old_hashes():
    from prigo_harness.run.worker import Worker

    cfgs = {s: load("quick", policies=("dp",), dp_sampler=s) for s in ("ddpm10", "ddim", "ddpm")}
    assert load("quick", policies=("dp",)).hash() == cfgs["ddpm10"].hash()  # the default
    # DDIM-10 is what a manifest without the field ran: left out, so those runs keep their
    # hash; the others are named.
    assert "dp_sampler" not in cfgs["ddim"].to_dict()
    assert cfgs["ddpm10"].to_dict()["dp_sampler"] == "ddpm10" and cfgs["ddpm"].to_dict()["dp_sampler"] == "ddpm"
    assert len({c.hash() for c in cfgs.values()}) == 3
    got = {s: Worker(c, None).policy("libero_goal", "dp") for s, c in cfgs.items()}
    assert {s: (p.sampler, p.steps) for s, p in got.items()} == {"ddpm10": ("ddpm", 10), "ddim": ("ddim", 10), "ddpm": ("ddpm", 100)}
    assert Worker(cfgs["ddpm10"], None).policy("libero_goal", "fp").sampler is None  # FP: Euler-10
    with pytest.raises(ConfigError, match="unknown dp_sampler 'euler'"):
        load("quick", dp_sampler="euler")


def test_variant_reaches_the_workers_env_and_keeps_default_hashes():
    from prigo_harness.run.worker import Worker

    base, shifted = load("quick", suites=("libero_goal",)), load("quick", suites=("libero_goal",), variant="shifted")
    assert "variant" not in base.to_dict() and shifted.to_dict()["variant"] == "shifted"
    assert base.hash() != shifted.hash()
    key = episode_keys(shifted)[0]
    assert (key.suite, key.task, key.init_state, key.arm) == ("libero_goal", 0, 0, "nopg")
    for cfg in (base, shifted):
        env, owned = Worker(cfg, None).env(key)
        assert env.unwrapped.variant == cfg.variant and not owned
        env.close()
    with pytest.raises(ConfigError, match="unknown variant 'tilted'"):
        load("quick", variant="tilted")
    with pytest.raises(ConfigError, match="variant .shifted.: metaworld_mt10 has only nominal"):
        load("quick", suites=("metaworld_mt10",), variant="shifted")


def test_what_runs_is_what_the_manifest_and_header_show():
    """The shipped profile's guided arms run the calibrated per-policy settings, not the
    config's `guidance` (the core's defaults): guidance_in_effect, the manifest and the
    run's header say so."""
    from prigo_harness.run.config import Runtime
    from prigo_harness.run.progress import header
    from prigo_harness.run.runner import manifest

    cfg = load("quick", suites=("libero_goal",))
    eff = cfg.guidance_in_effect()
    assert set(eff) == {"dp", "fp"} and all(s is cfg.guidance_for(p) for p, s in eff.items())
    assert cfg.guidance.eta == 0.05 and {s.eta for s in eff.values()} == {2.0}  # the profile's, not the default
    from prigo_harness.run.config import read_guidance_profile, suites_dir

    shipped = read_guidance_profile(str(suites_dir() / "guidance_calibrated.toml"))["fp"]
    man = manifest(cfg, Runtime(), {})
    assert man["guidance_in_effect"]["fp"]["step_rule"] == "backtracking" == shipped["step_rule"]
    assert man["guidance_in_effect"]["fp"]["max_step"] == shipped["max_step"]
    text = header(cfg, Runtime(), "h", 1, 0, Path("out"))
    assert f"guidance  fp: backtracking steps of at most {shipped['max_step']:g}, eta 2" in text and "eta 0.05" not in text
    assert load("quick", arms=("nopg",)).guidance_in_effect() == {}
