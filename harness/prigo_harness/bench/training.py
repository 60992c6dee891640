"""Benchmark of policy training throughput (`python -m prigo_harness bench-training`):
the harness's native trainer (candle, ``_core.train_policy``) against LeRobot's torch
DiffusionPolicy at the same architecture size and batch, written to
``results/bench/training.md``.

Both sides train a conditional 1-D U-Net on chunks of H = 16 actions of dimension 7 from
2 observation steps of the shipped libero_goal checkpoints' observation width, batch 64,
lr 1e-3. The figure is samples per second: optimizer steps per second times the batch.

* native: ``_core.train_policy`` on synthetic demos of the shipped shape (the real
  libero_goal instructions, so the text encoder and the parameter count are the shipped
  ones). A step there is the whole loop: drawing and normalising the batch, the loss,
  backward, AdamW and the EMA update. Twice per cell: with the step's GEMMs on the
  AVX-512 kernel (``nn/gemm_wide.rs``, the default where the CPU has AVX-512F) and on
  gemm's AVX2 kernels (``wide_gemms=False``, how every training before 2026-12-22 ran). The progress callback (every step) timestamps the
  steps; the first ``--warmup`` steps and the setup before them are not timed. candle
  reads ``RAYON_NUM_THREADS`` once, when it first runs, so each measurement is a fresh
  subprocess with the thread count in its environment.
* torch: LeRobot's ``DiffusionPolicy`` in the policy environment (a subprocess of
  ``.venv-policy``), ``torch.set_num_threads(n)``; a step is ``policy.forward(batch)``,
  ``loss.backward()`` and ``AdamW.step()`` on a fresh random batch (no EMA, no data
  loading: the bare network work). LeRobot refuses a policy without images or an
  environment state, so the observation is split like the libero_goal LeRobot checkpoint:
  ``observation.state`` (9) + ``observation.environment_state`` (the rest), the same
  conditioning width. ``down_dims`` (c, 2c, 4c) is chosen so that its parameter count is
  the closest to the native one. LeRobot has no flow-matching policy of this kind, so the
  native FP is compared against the torch DP too.

The cells run interleaved (native at 1 thread, torch at 1, native at 2, torch at 2), round
by round, and each figure is the median over the rounds, so both sides see the same load
of a shared machine.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence

from ..cli import command_parser
from ..errors import ConfigError, PriGoError
from ..run.machine import machine

ROOT = Path(__file__).resolve().parents[3]
POLICY_PYTHON = ROOT / ".venv-policy" / "bin" / "python"
SHIPPED = ROOT / "checkpoints" / "libero_goal"
KINDS = {"diffusion": "dp", "flow": "fp"}
THREADS = (1, 2)
#: The native step's two GEMM routes (``wide_gemms``): the AVX-512 kernel, gemm's kernels.
NATIVE = {True: "wide", False: "gemm"}
NATIVE_LABEL = {"wide": "AVX-512 kernel", "gemm": "gemm's AVX2"}
BATCH, LR, STATE_DIM = 64, 1e-3, 9  # STATE_DIM: the proprioceptive part of the observation


def shipped_config() -> Dict[str, Any]:
    """The shipped libero_goal FP checkpoint's architecture and its parameter count."""
    meta = json.loads((SHIPPED / "fp.json").read_text())
    return {**meta["config"], "n_params": meta["training"]["n_params"]}


# ------------------------------------------------------- native side (a subprocess)
def _native_worker(kind: str, steps: int, warmup: int, wide: bool) -> None:
    """One timed training run; prints a JSON line."""
    import tempfile
    import tomllib

    import numpy as np

    from .. import _core

    cfg = shipped_config()
    with open(ROOT / "suites" / "libero_goal.toml", "rb") as f:
        instructions = [t["instruction"] for t in tomllib.load(f)["tasks"]]
    rng = np.random.default_rng(0)
    n_ep, length = len(instructions), 100
    obs = rng.normal(size=(n_ep * length, cfg["obs_dim"]))
    actions = np.clip(rng.normal(size=(n_ep * length, cfg["action_dim"])) * 0.5, -1, 1)
    arch = {k: cfg[k] for k in ("horizon", "n_action_steps", "n_obs_steps", "text_dim", "unet", "diffusion")}
    stamps: List[float] = []
    with tempfile.TemporaryDirectory() as tmp:
        p = _core.train_policy(obs, actions, [length * (i + 1) for i in range(n_ep)], instructions, kind=kind,
                               out=f"{tmp}/policy", config=json.dumps(arch), steps=warmup + steps, batch_size=BATCH,
                               lr=LR, seed=0, log_every=1, wide_gemms=wide,
                               progress=lambda step, loss: stamps.append(time.perf_counter()))
    # stamps[k] is taken after step k + 1: time the steps after the warm-up ones only
    seconds = stamps[-1] - stamps[warmup - 1]
    print(json.dumps({"seconds": seconds, "steps": steps, "n_params": json.loads(p.meta_json)["training"]["n_params"],
                      "threads": os.environ.get("RAYON_NUM_THREADS")}), flush=True)


def native_run(kind: str, threads: int, steps: int, warmup: int, wide: bool) -> Dict[str, Any]:
    env = {**os.environ, "RAYON_NUM_THREADS": str(threads),
           "PYTHONPATH": os.pathsep.join([str(ROOT / "harness"), os.environ.get("PYTHONPATH", "")])}
    cmd = [sys.executable, "-m", "prigo_harness.bench.training", "--native-worker", kind,
           "--steps", str(steps), "--warmup", str(warmup)] + ([] if wide else ["--gemm-kernels"])
    out = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=1800)
    lines = [ln for ln in out.stdout.splitlines() if ln.startswith("{")]
    if out.returncode != 0 or not lines:
        raise RuntimeError(f"native {kind} run failed ({out.returncode}):\n{out.stderr[-3000:]}")
    return json.loads(lines[-1])


# ------------------------------------------------------- torch side (policy env)
def _torch_worker() -> None:
    """Reads one JSON command per line on stdin, answers one JSON line on stdout."""
    from importlib.metadata import version

    import torch
    from lerobot.configs.types import FeatureType, PolicyFeature
    from lerobot.policies.diffusion.configuration_diffusion import DiffusionConfig
    from lerobot.policies.diffusion.modeling_diffusion import DiffusionPolicy

    torch.set_num_interop_threads(1)  # only the intra-op pool is the one set_num_threads sizes
    cfg = shipped_config()
    obs_dim, act_dim, h, n_obs = cfg["obs_dim"], cfg["action_dim"], cfg["horizon"], cfg["n_obs_steps"]
    unet = cfg["unet"]

    def build(c: int) -> Any:
        torch.manual_seed(0)
        dc = DiffusionConfig(
            input_features={"observation.state": PolicyFeature(FeatureType.STATE, (STATE_DIM,)),
                            "observation.environment_state": PolicyFeature(FeatureType.ENV, (obs_dim - STATE_DIM,))},
            output_features={"action": PolicyFeature(FeatureType.ACTION, (act_dim,))},
            down_dims=(c, 2 * c, 4 * c), horizon=h, n_obs_steps=n_obs, n_action_steps=cfg["n_action_steps"], device="cpu",
            kernel_size=unet["kernel_size"], n_groups=unet["n_groups"], diffusion_step_embed_dim=unet["time_embed_dim"])
        return DiffusionPolicy(dc).train()

    count = lambda m: sum(p.numel() for p in m.parameters())  # noqa: E731
    # Parameters grow with c: walk up in steps of n_groups (GroupNorm needs multiples) and
    # keep the closest count to the native one.
    best = None
    for c in range(unet["n_groups"], 257, unet["n_groups"]):
        n = count(build(c))
        if best is None or abs(n - cfg["n_params"]) < abs(best[1] - cfg["n_params"]):
            best = (c, n)
        if n > cfg["n_params"]:
            break
    policy = build(best[0])
    opt = torch.optim.AdamW(policy.parameters(), lr=LR, betas=policy.config.optimizer_betas,
                            eps=policy.config.optimizer_eps, weight_decay=policy.config.optimizer_weight_decay)

    def step() -> None:
        batch = {"observation.state": torch.randn(BATCH, n_obs, STATE_DIM),
                 "observation.environment_state": torch.randn(BATCH, n_obs, obs_dim - STATE_DIM),
                 "action": torch.randn(BATCH, h, act_dim), "action_is_pad": torch.zeros(BATCH, h, dtype=torch.bool)}
        loss, _ = policy.forward(batch)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()

    for line in sys.stdin:
        msg = json.loads(line)
        if msg["cmd"] == "setup":
            reply: Dict[str, Any] = {"n_params": best[1], "down_dims": [best[0], 2 * best[0], 4 * best[0]],
                                     "torch": torch.__version__, "lerobot": version("lerobot")}
        else:
            torch.set_num_threads(msg["threads"])
            for _ in range(msg["warmup"]):
                step()
            t = time.perf_counter()
            for _ in range(msg["steps"]):
                step()
            reply = {"seconds": time.perf_counter() - t, "steps": msg["steps"], "threads": torch.get_num_threads()}
        print(json.dumps(reply), flush=True)


class _Torch:
    """The policy-environment subprocess, kept for the whole benchmark (LeRobot takes
    seconds to import)."""

    def __init__(self) -> None:
        if not POLICY_PYTHON.is_file():
            raise ConfigError(f"the torch side needs the policy environment at {POLICY_PYTHON} (bash scripts/setup.sh)")
        env = {**os.environ, "HF_HUB_OFFLINE": "1", "PYTHONPATH": str(ROOT / "harness")}
        self.proc = subprocess.Popen([str(POLICY_PYTHON), "-m", "prigo_harness.bench.training", "--torch-worker"],
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, env=env)

    def ask(self, **msg: Any) -> Dict[str, Any]:
        assert self.proc.stdin and self.proc.stdout
        self.proc.stdin.write(json.dumps(msg) + "\n")
        self.proc.stdin.flush()
        line = self.proc.stdout.readline()
        while line and not line.startswith("{"):  # LeRobot may print while it loads
            line = self.proc.stdout.readline()
        if not line:
            raise RuntimeError("the torch worker died (its error is above)")
        return json.loads(line)

    def close(self) -> None:
        if self.proc.stdin:
            self.proc.stdin.close()
        self.proc.wait(30)


# ------------------------------------------------------------------ the benchmark
def measure(kinds: Sequence[str], steps: int, warmup: int, rounds: int) -> Dict[str, Any]:
    """samples/s of every measurement, keyed by cell ("native flow 1", "torch 2")."""
    torch_side = _Torch()
    rates: Dict[str, List[float]] = {}
    params: Dict[str, int] = {}
    try:
        info = torch_side.ask(cmd="setup")
        for round_ in range(rounds):
            for threads in THREADS:
                for i, kind in enumerate(kinds):
                    # Both native kernels back to back, in alternating order.
                    for wide in ((True, False) if round_ % 2 == 0 else (False, True)):
                        r = native_run(kind, threads, steps, warmup, wide)
                        params[kind] = r["n_params"]
                        rates.setdefault(f"native {kind} {threads} {NATIVE[wide]}", []).append(BATCH * r["steps"] / r["seconds"])
                    if i == 0:  # torch right after the first native kind: the closest in time
                        t = torch_side.ask(cmd="time", threads=threads, steps=steps, warmup=warmup)
                        rates.setdefault(f"torch {threads}", []).append(BATCH * t["steps"] / t["seconds"])
    finally:
        torch_side.close()
    from .. import _core  # not at module level: the torch worker runs this module in the policy environment

    return {"rates": rates, "native_params": params, "torch": info, "avx512f": _core.training_route(True) == "avx512"}


def report(m: Dict[str, Any], command: str, kinds: Sequence[str], steps: int, warmup: int, rounds: int,
           load: Sequence[float]) -> str:
    med = {k: statistics.median(v) for k, v in m["rates"].items()}
    t = m["torch"]
    native_params = ", ".join(f"{KINDS[k].upper()} {n:,}" for k, n in m["native_params"].items())
    lines = [
        "# Training throughput: native (candle) vs LeRobot's torch DiffusionPolicy", "",
        f"`{command}`", "",
        f"Machine: {machine()['cpu']}, {os.cpu_count()} cores, load average {load[0]:.2f} / {load[1]:.2f} / {load[2]:.2f} "
        f"(1 / 5 / 15 min) at the start; torch {t['torch']}, lerobot {t['lerobot']}.", "",
        f"Parameters: native {native_params} (the shipped libero_goal architecture, text encoder included); "
        f"torch DP {t['n_params']:,} (down_dims {tuple(t['down_dims'])}, the closest count to the native one).", "",
        f"Batch {BATCH}, H = 16, action dim 7, 2 observation steps; {steps} timed steps per measurement after {warmup} "
        f"untimed ones; medians over {rounds} round(s), native and torch interleaved. A native step is the whole "
        "training loop (batch drawing, loss, backward, AdamW, EMA); a torch step is forward, backward and AdamW on a "
        "random batch. LeRobot has no flow-matching policy of this kind: the native FP is compared against the torch DP.", "",
        "| side | policy | threads | samples/s | steps/s | samples/s per round |",
        "|---|---|---|---|---|---|",
    ]
    cells = [(f"native {k} {n} {g}", f"native, {NATIVE_LABEL[g]}", KINDS[k].upper(), n) for n in THREADS for k in kinds for g in NATIVE_LABEL]
    cells += [(f"torch {n}", "torch", "DP", n) for n in THREADS]
    for key, side, name, n in cells:
        per_round = ", ".join(f"{r:.0f}" for r in m["rates"][key])
        lines.append(f"| {side} | {name} | {n} | {med[key]:.1f} | {med[key] / BATCH:.2f} | {per_round} |")
    # This machine's speed drifts 2x within a minute (a shared host), and noise only slows a
    # run down: so beside the medians, the best rounds, and the median of the per-round
    # ratios of cells measured seconds apart (each round runs every cell once).
    def ratios(a: str, b: str) -> str:
        ra, rb = m["rates"][a], m["rates"][b]
        per_round = statistics.median(x / y for x, y in zip(ra, rb))
        return f"{med[a] / med[b]:.2f} | {max(ra) / max(rb):.2f} | {per_round:.2f}"

    lines += ["", "| native policy | threads | native GEMMs | native / torch: medians | best rounds | median of per-round ratios |",
              "|---|---|---|---|---|---|"]
    for k in kinds:
        for n in THREADS:
            for g, label in NATIVE_LABEL.items():
                lines.append(f"| {KINDS[k].upper()} | {n} | {label} | {ratios(f'native {k} {n} {g}', f'torch {n}')} |")
    lines += ["", "| native policy | threads | AVX-512 kernel / gemm's AVX2: medians | best rounds | median of per-round ratios |",
              "|---|---|---|---|---|"]
    for k in kinds:
        for n in THREADS:
            lines.append(f"| {KINDS[k].upper()} | {n} | {ratios(f'native {k} {n} wide', f'native {k} {n} gemm')} |")
    if not m.get("avx512f", True):
        lines += ["", "This CPU has no AVX-512F: both native routes ran gemm's kernels."]
    return "\n".join(lines) + "\n"


def main(argv: Optional[Sequence[str]] = None) -> int:
    ap = command_parser("bench-training", __doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=60, help="timed optimizer steps per measurement")
    ap.add_argument("--warmup", type=int, default=5, help="untimed steps before them")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--kinds", nargs="+", choices=list(KINDS), default=list(KINDS))
    ap.add_argument("--out", default="results/bench/training.md")
    ap.add_argument("--native-worker", metavar="KIND", help=argparse.SUPPRESS)
    ap.add_argument("--torch-worker", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--gemm-kernels", action="store_true", help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.torch_worker:
        _torch_worker()
        return 0
    if a.native_worker:
        _native_worker(a.native_worker, a.steps, a.warmup, wide=not a.gemm_kernels)
        return 0
    if a.steps < 1 or a.warmup < 1 or a.rounds < 1:
        ap.error("--steps, --warmup and --rounds must be at least 1")
    command = "python -m prigo_harness bench-training " + " ".join(argv if argv is not None else sys.argv[1:])
    load = os.getloadavg()
    try:
        m = measure(a.kinds, a.steps, a.warmup, a.rounds)
    except PriGoError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    text = report(m, command.strip(), a.kinds, a.steps, a.warmup, a.rounds, load)
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    Path(a.out).write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
