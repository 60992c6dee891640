"""``panet-online``: PANets' online accuracy on recorded oracle-arm episodes, side by side.

Scores each PANet (``--panets NAME=CHECKPOINT``, the first is the baseline) on the files
``panet-dagger`` wrote (``--files``: the oracle arm's episodes of one policy each, recorded
on calibration states to measure, on training states to learn) exactly as ``run`` scores
the oracle arm (:func:`~prigo_harness.training.panet_dagger.episode_hits`). The states are
the same for every PANet (the oracle guided the policy, PANet only predicted beside it), so
the comparison is paired: per file, the steps each PANet matched (Wilson 95% interval; steps
of one episode are not independent, so the interval is too narrow) and, against the
baseline, the episodes where it matched more steps or fewer, with the exact two-sided sign
test on them (McNemar's on episodes: the paired test of this comparison).

Example (the shipped PANet against itself on one recorded episode: no episode differs):
    >>> import tempfile
    >>> from pathlib import Path
    >>> from prigo_harness.training.panet_dagger import main as record
    >>> d = Path(tempfile.mkdtemp())
    >>> record(["--suite", "libero_goal", "--policies", "fp", "--tasks", "press_the_button", "--episodes", "1",
    ...         "--step-budget", "16", "--first-init-state", "50", "--out", str(d / "cal.hdf5"), "--no-progress"])
    0
    >>> from prigo_harness.policies.checkpoints import checkpoint_path
    >>> ck = checkpoint_path("libero_goal", "panet_full")
    >>> rows = compare("libero_goal", [d / "cal.hdf5"], {"shipped": ck, "again": ck})
    >>> [(r.panet, r.steps, r.better, r.worse) for r in rows]
    [('shipped', 16, 0, 0), ('again', 16, 0, 0)]
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Optional, Sequence

import numpy as np

from ..cli import command_parser
from ..errors import ConfigError
from ..suite_kinds import LIBERO


@dataclass
class Row:
    """One PANet on one file (``file`` "all": every file's episodes)."""

    file: str
    panet: str
    hits: int
    steps: int
    episodes: int
    #: Episodes where this PANet matched more (fewer) steps than the baseline.
    better: int = 0
    worse: int = 0

    def cells(self) -> list[str]:
        from .. import _core

        lo, hi = _core.wilson_interval(self.hits, self.steps)
        p = _core.mcnemar_exact(self.better, self.worse) if self.better + self.worse else 1.0
        return [self.file, self.panet, str(self.episodes), str(self.steps),
                f"{100 * self.hits / self.steps:.1f}% [{100 * lo:.1f}, {100 * hi:.1f}]", f"{self.better} / {self.worse}", f"{p:.2g}"]


Scored = dict[str, dict[str, list]]  # file name -> PANet name -> its ScoredEpisodes


def score(suite: str, files: Sequence[Path], panets: dict[str, Path]) -> Scored:
    """Every PANet's class at every step of every file (each file scored once per PANet)."""
    from ..training.panet_dagger import episode_predictions

    if not panets:
        raise ConfigError("panet-online needs at least one PANet")
    if len({Path(p).name for p in files}) != len(files):
        raise ConfigError(f"panet-online names each file's rows by its name, and two of {[str(p) for p in files]} share one")
    return {Path(p).name: {name: episode_predictions(Path(p), suite, ck) for name, ck in panets.items()} for p in files}


def compare(suite: str, files: Sequence[Path], panets: dict[str, Path], scored: Optional[Scored] = None) -> list[Row]:
    """Rows per file and PANet, then the files together (when more than one)."""
    scored = score(suite, files, panets) if scored is None else scored
    rows: list[Row] = []
    totals: dict[str, Row] = {name: Row("all", name, 0, 0, 0) for name in panets}
    for file, per_panet in scored.items():
        per = {name: [(int((e.pred == e.oracle).sum()), len(e.oracle)) for e in eps] for name, eps in per_panet.items()}
        base = next(iter(per.values()))
        for name, eps in per.items():
            row = Row(file, name, sum(h for h, _ in eps), sum(n for _, n in eps), len(eps),
                      sum(h > b for (h, _), (b, _) in zip(eps, base)), sum(h < b for (h, _), (b, _) in zip(eps, base)))
            rows.append(row)
            t = totals[name]
            t.hits, t.steps, t.episodes, t.better, t.worse = (t.hits + row.hits, t.steps + row.steps, t.episodes + row.episodes,
                                                                t.better + row.better, t.worse + row.worse)
    return rows + (list(totals.values()) if len(scored) > 1 else [])


def table(rows: Sequence[Row]) -> str:
    head = ["file", "PANet", "episodes", "steps", "online accuracy [Wilson 95%]", "episodes better / worse than the first",
            "sign test p"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    return "\n".join(lines + ["| " + " | ".join(r.cells()) + " |" for r in rows]) + "\n"


def confusion(scored: Scored) -> str:
    """Per PANet, over every file: the oracle's class against PANet's, step by step (rows
    the oracle's), each class's recall and share of the steps, and the ceiling of a single
    class held per chunk (the paper's one prediction per chunk: the chunk's most frequent
    oracle class; a PANet of one class per position is not bound by it)."""
    from ..training.panet_dagger import held_ceiling
    from ..vocabulary import CLASS_NAMES

    names = next(iter(scored.values())).keys()
    out = []
    for name in names:
        eps = [e for per in scored.values() for e in per[name]]
        m = np.zeros((len(CLASS_NAMES), len(CLASS_NAMES)), dtype=np.int64)
        for e in eps:
            np.add.at(m, (e.oracle, e.pred), 1)
        ceil, steps = held_ceiling(eps)
        out += [f"### {name}: {100 * np.trace(m) / m.sum():.1f}% of {m.sum()} steps; a class held per chunk scores "
                f"at most {100 * ceil / steps:.1f}%", "",
                "| oracle \\ PANet | " + " | ".join(CLASS_NAMES) + " | recall | share |", "|" + "---|" * (len(CLASS_NAMES) + 3)]
        for i, c in enumerate(CLASS_NAMES):
            n = int(m[i].sum())
            out.append(f"| {c} | " + " | ".join(str(int(v)) for v in m[i]) +
                       f" | {f'{100 * m[i, i] / n:.1f}%' if n else '-'} | {100 * n / m.sum():.1f}% |")
        out.append("")
    return "\n".join(out)


def _panet(text: str) -> tuple[str, Path]:
    name, sep, path = text.partition("=")
    if not sep or not name or not path:
        raise ConfigError(f"--panets takes NAME=CHECKPOINT, got {text!r}")
    return name, Path(path)


def main(argv: Optional[Sequence[str]] = None) -> int:
    ap = command_parser("panet-online", __doc__)
    ap.add_argument("--suite", required=True, choices=LIBERO.suites)
    ap.add_argument("--files", type=Path, nargs="+", required=True, help="panet-dagger files (one policy each)")
    ap.add_argument("--panets", nargs="+", required=True, help="NAME=CHECKPOINT, the first the baseline")
    ap.add_argument("--confusion", action="store_true", help="also each PANet's per-class confusion against the oracle")
    ap.add_argument("--out", type=Path, default=None, help="also write the table here (markdown)")
    a = ap.parse_args(argv)
    panets = dict(_panet(p) for p in a.panets)
    if len(panets) != len(a.panets):
        raise ConfigError("--panets names must differ")
    scored = score(a.suite, a.files, panets)
    text = table(compare(a.suite, a.files, panets, scored))
    if a.confusion:
        text += "\n" + confusion(scored)
    print(text, end="")
    if a.out:
        a.out.parent.mkdir(parents=True, exist_ok=True)
        a.out.write_text(text)
    return 0
