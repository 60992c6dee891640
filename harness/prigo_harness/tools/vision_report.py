"""The vision row's report (``scripts/vision_row.sh report``): ``results/vision.md`` and
``results/vision/`` (the training loss curve as CSV and PNG, the evaluation's tables).

It reads what the script left in its work folder: ``train.log`` (lerobot-train's log
lines, ``step:K ... loss:L``: the mean loss since the last line) and ``eval/`` (the run
of the trained policy through the harness: its records, manifest and tables).

    python -m prigo_harness.tools.vision_report build/vision --out results/vision
"""

from __future__ import annotations

import argparse
import json
import re
import shutil
from pathlib import Path
from typing import List, Optional, Tuple

from .. import _core
from ..errors import PriGoError, RecordsError

_LINE = re.compile(r"step:(\d+(?:\.\d+)?)([KMB]?)\b.*?\bloss:([0-9.]+)")
_SCALE = {"": 1, "K": 1_000, "M": 1_000_000, "B": 1_000_000_000}


def loss_curve(log: Path) -> List[Tuple[int, float]]:
    """(step, mean loss since the previous line) of a lerobot-train log."""
    out = []
    for line in log.read_text(errors="replace").splitlines():
        m = _LINE.search(line)
        if m:
            out.append((int(round(float(m.group(1)) * _SCALE[m.group(2)])), float(m.group(3))))
    return out


def arm_rates(records: List[dict]) -> List[Tuple[str, int, int]]:
    """(arm, successes, episodes) per arm, errors left out."""
    rows = []
    for arm in ("nopg", "pg", "oracle"):
        got = [r for r in records if r["arm"] == arm and "error" not in r]
        if got:
            rows.append((arm, sum(bool(r.get("success")) for r in got), len(got)))
    return rows


def write(work: Path, out: Path) -> str:
    from ..run.records import read_records

    curve = loss_curve(work / "train.log")
    if not curve:
        raise RecordsError(f"{work / 'train.log'} holds no lerobot-train loss lines")
    out.mkdir(parents=True, exist_ok=True)
    (out / "loss.csv").write_text("step,loss\n" + "".join(f"{s},{v}\n" for s, v in curve))
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(5, 3))
        ax.plot([s for s, _ in curve], [v for _, v in curve])
        ax.set(xlabel="training step", ylabel="loss (mean since last log)", yscale="log", title="vision DP, lerobot-train")
        fig.tight_layout()
        fig.savefig(out / "loss.png", dpi=120)
        plt.close(fig)
    except ImportError:
        pass
    eval_dir = work / "eval"
    records = read_records(eval_dir / "records.jsonl")
    man = json.loads((eval_dir / "manifest.json").read_text())
    if (eval_dir / "tables").is_dir():
        shutil.copytree(eval_dir / "tables", out / "tables", dirs_exist_ok=True)
    shutil.copy(eval_dir / "manifest.json", out / "manifest.json")
    shutil.copy(eval_dir / "records.jsonl", out / "records.jsonl")
    ident = next(iter(v.get("identity", {}) for k, v in man.get("checkpoints", {}).items() if "identity" in v), {})
    lines = [
        "# A vision policy through the wrapper", "",
        "One small LeRobot DiffusionPolicy that sees (ResNet-18 from random init, agentview at 64 px), trained by an "
        "unchanged `lerobot-train` on camera demos written by `export-lerobot --cameras`, then run by the harness with "
        "the same camera (`run --cameras agentview --image-size 64`), unguided, guided by PANet and by the oracle. "
        "Made by `bash scripts/vision_row.sh` (its commands; CPU-sized: one task, 20 demos).", "",
        f"- Task: libero_goal `press_the_button`, evaluation init states {man['config'].get('first_init_state', 0)}.."
        f"{man['config'].get('first_init_state', 0) + man['config']['n_init_states'] - 1}; demos from training states 1000 on.",
        f"- Policy: {ident.get('parameters', '?'):,} parameters, {ident.get('sampler', '?')}-{ident.get('steps', '?')}, "
        f"n_obs_steps {ident.get('n_obs_steps', '?')}, horizon {ident.get('horizon', '?')}; weights sha256 "
        f"`{str(ident.get('weights_sha256', '?'))[:16]}`.",
        f"- Training: {curve[-1][0]:,} steps at batch 32 on one CPU thread; loss {curve[0][1]:.3f} at step {curve[0][0]} -> "
        f"{curve[-1][1]:.3f} (`vision/loss.csv`, `vision/loss.png`).", "",
        "| arm | success | 95% Wilson interval | episodes | vs nopg: won / lost, exact McNemar p |", "|---|---|---|---|---|",
    ]
    base = {r["init_state"]: bool(r.get("success")) for r in records if r["arm"] == "nopg" and "error" not in r}
    for arm, k, n in arm_rates(records):
        lo, hi = _core.wilson_interval(k, n)
        pairs = [(base[r["init_state"]], bool(r.get("success"))) for r in records
                 if r["arm"] == arm and "error" not in r and r["init_state"] in base]
        won, lost = sum(g and not b for b, g in pairs), sum(b and not g for b, g in pairs)
        paired = "-" if arm == "nopg" else f"{won} / {lost}, {_core.mcnemar_exact(lost, won):.3f}"
        lines.append(f"| {arm} | {100 * k / n:.0f}% | [{100 * lo:.0f}, {100 * hi:.0f}] | {n} | {paired} |")
    lines += ["", f"An early checkpoint, not a converged one: {curve[-1][0]:,} steps on one CPU thread (about 2.6 s a step "
              "here, most of it PyAV decoding the batch's video frames), with the loss still falling. Ten pairs per arm "
              "can show no difference of guidance; this row shows that a policy that sees runs through the same "
              "wrapper, pairing and tables as the state policies. The guidance target is the harness's state-based "
              "PANet, whatever the policy sees. The full tables are in `vision/tables/`."]
    text = "\n".join(lines) + "\n"
    out.with_suffix(".md").write_text(text)
    return text


def main(argv: Optional[List[str]] = None) -> int:
    p = argparse.ArgumentParser(prog="python -m prigo_harness.tools.vision_report", description=__doc__.split("\n\n")[0])
    p.add_argument("work", type=Path, help="the work folder of scripts/vision_row.sh (train.log, eval/)")
    p.add_argument("--out", type=Path, default=Path("results/vision"))
    a = p.parse_args(argv)
    try:
        print(write(a.work, a.out))
    except (PriGoError, OSError) as e:
        print(f"error: {e}")
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
