"""The report tools, each a ``python -m prigo_harness <command>`` with ``main(argv)``, on
tiny sizes: expert-report (the sweep and the label histograms) and bench-envs."""

import pytest
from prigo_harness.bench import envs as bench_envs
from prigo_harness.tools import expert_report
from prigo_harness.training import demos
from prigo_harness.envs.spec import load_suite
from prigo_harness.vocabulary import CLASS_NAMES, METAWORLD_SUITES, SUITES


def test_expert_report_sweep(tmp_path):
    out = tmp_path / "experts.md"
    assert expert_report.main(["--suites", "libero_goal", "--states", "1", "--workers", "1", "--chains", "1",
                               "--out", str(out)]) == 0
    text = out.read_text()
    # The noise-free expert presses the button from init state 0 in 54 steps.
    assert "| libero_goal | press_the_button | 1/1 | 100% | 54 | 300 |" in text
    # Chain 0 completes all five subtasks.
    assert "| completed subtasks >= | 1 | 2 | 3 | 4 | 5 | avg. length |" in text
    assert "| rate | 100% | 100% | 100% | 100% | 100% | 5.00 |" in text


def test_expert_report_histograms(tmp_path):
    assert demos.main(["--suite", "libero_goal", "--tasks", "press_the_button", "--episodes", "1",
                       "--out", str(tmp_path / "demos"), "--no-progress"]) == 0
    out = tmp_path / "res" / "experts.md"
    out.parent.mkdir()
    assert expert_report.main(["--histograms", str(tmp_path / "demos"), "--out", str(out)]) == 0
    text = (tmp_path / "res" / "primitive_histograms.md").read_text()
    assert "| suite | demos | steps | " + " | ".join(CLASS_NAMES) + " |" in text
    assert "| libero_goal | 1 | 56 |" in text and "| all | 1 | 56 |" in text


def test_bench_envs_writes_a_row_per_env(tmp_path):
    out = tmp_path / "envs.md"
    assert bench_envs.main(["--steps", "5", "--rounds", "1", "--resets", "1", "--out", str(out)]) == 0
    from prigo_harness.bench.metaworld import SECTION

    robosuite, metaworld = out.read_text().split(SECTION)
    first = lambda text: [line.split(" | ")[0].lstrip("| ") for line in text.splitlines() if line.startswith("| ")][1:]  # noqa: E731
    assert first(robosuite) == ["Lift", *SUITES]
    assert first(metaworld) == [t.name for t in load_suite(METAWORLD_SUITES[0]).tasks] + ["**median**"]


def test_tool_commands_resolve_to_their_main():
    """The CLI's table points each tool command at a ``main(argv)`` of its module."""
    import importlib

    from prigo_harness import cli

    want = {
        "bench-envs": "prigo_harness.bench.envs:main",
        "expert-report": "prigo_harness.tools.expert_report:main",
        "build-reference": "prigo_harness.training.build_reference:main",
    }
    for name, target in want.items():
        module, _, func = cli.COMMANDS[name][0].partition(":")
        assert f"{module}:{func or 'main'}" == target, name
        assert callable(getattr(importlib.import_module(module), func or "main"))


def test_every_command_resolves_and_the_usage_puts_the_users_first(capsys):
    """Every command of the table imports its main; the usage lists the user's commands
    first and the benchmarks last, and `bench NAME` is `bench-NAME`."""
    import importlib

    from prigo_harness import cli

    for name, (target, _) in cli.COMMANDS.items():
        module, _, func = target.partition(":")
        assert callable(getattr(importlib.import_module(module), func or "main")), name
    text = cli.usage()
    assert text.index("  run ") < text.index("  build-reference ") < text.index("  runner ")
    assert cli.main(["bench", "nope"]) == 2 and "unknown command 'bench-nope'" in capsys.readouterr().err
    assert cli.main(["bench"]) == 2


def test_bad_input_a_command_raises_is_one_line_and_exit_status_2(capsys):
    """A harness error out of a command's main (here an option out of range, found after
    argparse) is reported as argparse reports its own errors: one line, status 2."""
    from prigo_harness import cli

    assert cli.main(["build-reference", "--select-from", "1.5"]) == 2
    err = capsys.readouterr().err
    assert err == "python -m prigo_harness build-reference: error: --select-from must be a fraction in [0, 1), not 1.5\n"
    assert cli.main(["build-reference", "--round-seeds", "-1"]) == 2
    assert "Traceback" not in capsys.readouterr().err


def test_the_loop_profile_puts_every_function_in_one_part():
    from prigo_harness.bench.loop_profile import PARTS, part_of, profile_loop

    assert part_of(("~", 0, "<method 'sample_chunk' of 'prigo_harness._core.NativePolicy' objects>")) == PARTS[0]
    assert part_of(("~", 0, "<method 'substeps' of 'prigo_harness._core.NativeStepper' objects>")) == PARTS[3]
    assert part_of(("/x/site-packages/robosuite/utils/observables.py", 214, "update")) == PARTS[5]
    assert part_of(("/x/prigo_harness/envs/native_stepping.py", 191, "advance_timers")) == PARTS[6]
    assert part_of(("/x/numpy/core/_methods.py", 101, "_mean")) == PARTS[-1]
    p = profile_loop("libero_goal", "fp", steps=16, rounds=1, root=None)  # the shipped checkpoints
    assert p["env_steps"] == 16 and p["chunks"] == 2
    assert set(p["seconds"]) == set(PARTS)
    # One chunk and one prediction per 8 steps, 25 substeps per step: all measured.
    assert all(p["seconds"][part] > 0 for part in PARTS[:2] + PARTS[3:4])


def test_every_command_parses_its_help_with_its_defaults(capsys):
    """Every command builds its parser with cli.command_parser: `--help` exits 0 and names
    the command, and an option with a default its help does not mention shows it."""
    from prigo_harness import cli

    for name in cli.COMMANDS:
        with pytest.raises(SystemExit) as e:
            cli.main([name, "--help"])
        out = capsys.readouterr().out
        assert e.value.code == 0 and f"python -m prigo_harness {name}" in out, name
    with pytest.raises(SystemExit):
        cli.main(["bench-runner", "--help"])
    assert "(default: libero_goal)" in capsys.readouterr().out
