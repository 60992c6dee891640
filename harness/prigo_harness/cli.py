"""The command line: `python -m prigo_harness <command> ...`.

Commands load their modules lazily, so `--help` and the core commands never import the
simulator.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from typing import Any, List, Optional

# command -> (module or "module:function", one-line help); the function defaults to main.
# Grouped as the usage lists them: the user's commands first, the maintainers' after.
GROUPS = (
    ('the benchmark and its results', {
        "run": ("prigo_harness.run.runner", "the paired PG / no-PG benchmark (default: --profile quick)"),
        "tables": ("prigo_harness.run.tables", "re-render tables and plots of a run folder; --trend DIR: the nightly trend"),
        "report": ("prigo_harness.report.html", "rebuild a run folder's HTML report (report/index.html); --trend DIR: the trend's index.html"),
        "plan": ("prigo_harness.report.plan", "how many init states per task a wanted effect needs at 80% power, from a pilot run's discordance"),
        "flip-curve": ("prigo_harness.report.flip_curve", "guidance's gain against its target's accuracy: oracle runs at several --oracle-flip, PANet and the placebo, each paired with its unguided twins and the placebo"),
        "replay": ("prigo_harness.report.replay", "re-render one recorded episode (--episode KEY) beside its twin as a video"),
        "calibrate": ("prigo_harness.calibration.calibrate:main", "choose guidance settings per policy on calibration init states (50-59); writes a guidance profile"),
    }),
    ('policies from outside', {
        "serve": ("prigo_harness.serving.serve", "serve a policy over WebSocket (LeRobot DP, any SamplingPolicy); run it in .venv-policy"),
        "export-lerobot": ("prigo_harness.serving.export:main", "a suite's HDF5 demos as a LeRobotDataset v3.0 (written by .venv-policy)"),
    }),
    ('training the reference policies', {
        "demos": ("prigo_harness.training.demos", "write scripted-expert demonstrations as HDF5"),
        "train-policy": ("prigo_harness.training.train:main_policy", "train a reference DP/FP policy (Rust, candle)"),
        "train-panet": ("prigo_harness.training.train:main_panet", "train a PANet primitive classifier (Rust, candle)"),
        "dagger": ("prigo_harness.training.dagger", "one DAgger round: the policy's own episodes from fresh training states, labelled by the re-entrant experts"),
        "panet-dagger": ("prigo_harness.training.panet_dagger:main", "PANet's own DAgger: the oracle arm's episodes from fresh training states, each step labelled with the oracle's look-ahead"),
        "learning-curves": ("prigo_harness.training.curves", "unguided success of a training run's snapshots on calibration init states; writes curves.csv/.png and the selection"),
        "build-reference": ("prigo_harness.training.build_reference:main", "rebuild every shipped checkpoint and results/reference.md"),
    }),
    ('reports and checks', {
        "chain-first-subtasks": ("prigo_harness.tools.chain_first_subtasks:main", "a chain policy on chains that start with given subtasks, from the evaluation and calibration scenes; which block moved in the failures"),
        "oracle-agreement": ("prigo_harness.tools.oracle_agreement:main", "the oracle's target, the running expert's labels and PANet against each other on the expert's own episodes"),
        "panet-online": ("prigo_harness.tools.panet_online:main", "PANets' online accuracy on recorded oracle-arm episodes (panet-dagger files), paired on the same states"),
        "pair-divergence": ("prigo_harness.tools.pair_divergence:main", "how far guided arms moved from their unguided twins (won/lost pairs, primitives, oracle target)"),
        "expert-report": ("prigo_harness.tools.expert_report:main", "the scripted experts on every init state (or --histograms DIR); writes results/experts.md"),
        "metaworld-experts": ("prigo_harness.tools.metaworld_experts:main", "Meta-World's scripted policies on a Meta-World suite; writes results/metaworld.md"),
        "metaworld-tables": ("prigo_harness.tools.metaworld_tables:main", "per-task success of a Meta-World run (Wilson, McNemar); writes results/metaworld.md"),
        "verify-stepping": ("prigo_harness.tools.verify_stepping", "native vs robosuite stepping on every suite; writes results/stepping_equality.md"),
    }),
    ('benchmarks (python -m prigo_harness bench NAME, or bench-NAME)', {
        "bench-runner": ("prigo_harness.bench.runner", "benchmark the full loop and the workers; writes results/bench/runner.md"),
        "bench-scale": ("prigo_harness.bench.scale", "process pool vs Ray, and the full profile projected; writes results/bench/scale.md"),
        "bench-render": ("prigo_harness.bench.render", "env steps/s state-only vs with 1 / 2 cameras at 84, 128, 224 px; writes results/bench/render.md"),
        "bench-core": ("prigo_harness.bench.core", "benchmark the Rust core; writes results/bench/core.md"),
        "bench-stepping": ("prigo_harness.bench.stepping", "env steps/s native vs robosuite stepping; writes results/bench/stepping.md"),
        "bench-models": ("prigo_harness.bench.models", "benchmark the native networks; writes results/bench/models.md"),
        "bench-envs": ("prigo_harness.bench.envs:main", "env steps/s of every suite against robosuite's Lift; writes results/bench/envs.md"),
        "bench-lerobot-native": ("prigo_harness.bench.lerobot_native", "a LeRobot DP checkpoint per chunk: native vs torch, B 1 / 8, DDIM-10 / DDPM-100, guided; writes results/bench/lerobot_native.md"),
        "bench-remote": ("prigo_harness.bench.remote", "a served LeRobot DP per chunk: server vs in-process, guided vs not, native DP; writes results/bench/remote.md"),
        "bench-training": ("prigo_harness.bench.training", "training samples/s: native DP/FP vs LeRobot's torch DP, 1 / 2 threads; writes results/bench/training.md"),
    }),
)
COMMANDS = {name: entry for _, group in GROUPS for name, entry in group.items()}


class DefaultsHelpFormatter(argparse.HelpFormatter):
    """Every option's help ends with its default, read from the parser, so a new option
    needs no default spelled out in its help. Flags, options whose default is decided
    later (None: the run profile's, the suite's) and helps that already say what the
    default means are left as written."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        quiet = (action.default in (None, False, argparse.SUPPRESS) or not action.option_strings
                 or "default" in text or isinstance(action, argparse._HelpAction))
        return text if quiet else f"{text} (default: %(default)s)".strip()

    def _format_action(self, action: argparse.Action) -> str:
        if action.help is None and action.option_strings and action.default not in (None, False, argparse.SUPPRESS):
            action.help = "(default: %(default)s)"  # an option without a help text still shows it
        return super()._format_action(action)


class RawDefaultsHelpFormatter(argparse.RawDescriptionHelpFormatter, DefaultsHelpFormatter):
    """:class:`DefaultsHelpFormatter` keeping the description's own line breaks."""


def command_parser(command: str, description: Optional[str] = None, raw: bool = False, **kwargs: Any) -> argparse.ArgumentParser:
    """The parser of ``python -m prigo_harness COMMAND``: its prog, the first paragraph of
    ``description`` (a module docstring is fine; ``raw``: all of it, as written) and
    every option's default shown by :class:`DefaultsHelpFormatter`. Every command builds
    its parser here."""
    text = description.strip() if description else None
    if text and not raw:
        text = text.split("\n\n")[0]
    return argparse.ArgumentParser(prog=f"python -m prigo_harness {command}", description=text,
                                   formatter_class=RawDefaultsHelpFormatter if raw else DefaultsHelpFormatter, **kwargs)


def usage() -> str:
    lines = ["usage: python -m prigo_harness <command> [options]   (python -m prigo_harness <command> --help)"]
    for title, group in GROUPS:
        lines += ["", f"{title}:"]
        lines += [f"  {name.removeprefix('bench-') if name.startswith('bench-') else name:<18} {help_}" for name, (_, help_) in group.items()]
    return "\n".join(lines)


def main(argv: Optional[List[str]] = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if not args or args[0] in ("-h", "--help"):
        print(usage())
        return 0
    name, rest = args[0], args[1:]
    if name == "bench":  # bench NAME ...: the benchmark bench-NAME
        if not rest or rest[0] in ("-h", "--help"):
            print(usage())
            return 0 if rest else 2
        name, rest = f"bench-{rest[0]}", rest[1:]
    if name not in COMMANDS:
        print(f"unknown command {name!r}; valid: {', '.join(COMMANDS)}\n\n{usage()}", file=sys.stderr)
        return 2
    module, _, func = COMMANDS[name][0].partition(":")
    from .errors import InternalError, PriGoError

    try:
        return int(getattr(importlib.import_module(module), func or "main")(rest) or 0)
    except InternalError:
        raise  # a bug: its traceback is what a report needs
    except PriGoError as e:
        # Bad input that a command did not report itself (an option out of range, a missing
        # file): one line, as argparse reports an unknown option, and the same exit status.
        print(f"python -m prigo_harness {name}: error: {e}", file=sys.stderr)
        return 2
