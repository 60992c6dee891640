"""Benchmark of a LeRobot DiffusionPolicy checkpoint run natively against LeRobot's own
torch (`python -m prigo_harness bench-lerobot-native`, in the harness environment),
written to ``results/bench/lerobot_native.md``.

Per chunk (H = 16, the same observations and initial noise on both sides), B = 1 and 8,
DDIM-10 and DDPM-100, side by side in one run and interleaved cell by cell, round by
round, so both see the same load: torch in-process in the policy environment (a
subprocess of ``.venv-policy`` that times LeRobot's ``generate_actions`` with the
pre/post processors, ``torch.set_num_threads(1)``) and the native path in this process
(``_core.LeRobotPolicy.sample_chunk``, normalisation included, ``RAYON_NUM_THREADS=1``),
unguided and guided (eta 0.05 toward the reference libero_goal PANet's prediction;
alternated call by call with the unguided one). Each figure is the median of every
timed call over the rounds, the estimate least moved by the spikes of a shared machine.
The DDIM chunks of both sides are compared too (DDPM's per-step noise differs: torch
draws its own).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence

import numpy as np

from ..cli import command_parser
from ..policies.checkpoints import CHECKPOINTS


def _calls_ms(fn: Any, n: int) -> List[float]:
    """Milliseconds of each of n calls of fn."""
    out = []
    for _ in range(n):
        t = time.perf_counter()
        fn()
        out.append((time.perf_counter() - t) * 1e3)
    return out

SUITE = "libero_goal"
DEFAULT = CHECKPOINTS / "lerobot" / "libero_goal_dp"
POLICY_PYTHON = Path(__file__).resolve().parents[3] / ".venv-policy" / "bin" / "python"
CELLS = [(b, s) for s in ("ddim", "ddpm") for b in (1, 8)]
STEPS = {"ddim": 10, "ddpm": 100}


# ------------------------------------------------------- torch side (policy env)
def _torch_worker(checkpoint: str) -> None:
    """Reads one JSON command per line on stdin, answers one JSON line on stdout."""
    import torch
    from lerobot.policies.diffusion.modeling_diffusion import DiffusionPolicy, _make_noise_scheduler
    from lerobot.policies.factory import make_pre_post_processors

    torch.set_num_threads(1)
    policy = DiffusionPolicy.from_pretrained(checkpoint).eval()
    policy.config.device = "cpu"
    pre, post = make_pre_post_processors(policy.config, pretrained_path=checkpoint)
    cfg, diffusion = policy.config, policy.diffusion
    kwargs = dict(num_train_timesteps=cfg.num_train_timesteps, beta_start=cfg.beta_start, beta_end=cfg.beta_end,
                  beta_schedule=cfg.beta_schedule, clip_sample=cfg.clip_sample, clip_sample_range=cfg.clip_sample_range,
                  prediction_type=cfg.prediction_type)
    schedulers = {s: _make_noise_scheduler(s.upper(), **kwargs) for s in STEPS}
    s_dim = cfg.robot_state_feature.shape[0]
    obs = noise = None

    def chunk(b: int, sampler: str) -> Any:
        diffusion.noise_scheduler, diffusion.num_inference_steps = schedulers[sampler], STEPS[sampler]
        with torch.inference_mode():
            frames = [pre({"observation.state": obs[:b, i, :s_dim], "observation.environment_state": obs[:b, i, s_dim:]})
                      for i in range(obs.shape[1])]
            batch = {k: torch.stack([f[k] for f in frames], dim=1) for k in ("observation.state", "observation.environment_state")}
            return post(diffusion.conditional_sample(b, global_cond=diffusion._prepare_global_conditioning(batch),
                                                     noise=noise[:b]))

    for line in sys.stdin:
        msg = json.loads(line)
        if msg["cmd"] == "setup":
            obs = torch.tensor(msg["obs"], dtype=torch.float32)
            noise = torch.tensor(msg["noise"], dtype=torch.float32)
            reply: Dict[str, Any] = {"parameters": sum(p.numel() for p in policy.parameters()), "torch": torch.__version__}
        elif msg["cmd"] == "time":
            reply = {"ms": _calls_ms(lambda: chunk(msg["b"], msg["sampler"]), msg["iters"])}
        else:
            reply = {"chunk": chunk(msg["b"], msg["sampler"]).numpy().tolist()}
        print(json.dumps(reply), flush=True)


class _Torch:
    """The policy-environment subprocess."""

    def __init__(self, checkpoint: str) -> None:
        if not POLICY_PYTHON.is_file():
            raise SystemExit(f"error: the torch side needs the policy environment at {POLICY_PYTHON} (bash scripts/setup.sh)")
        env = {**os.environ, "HF_HUB_OFFLINE": "1", "OMP_NUM_THREADS": "1",
               "PYTHONPATH": str(Path(__file__).resolve().parents[2])}
        self.proc = subprocess.Popen([str(POLICY_PYTHON), "-m", "prigo_harness.bench.lerobot_native", "--torch-worker", checkpoint],
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, env=env)

    def ask(self, **msg: Any) -> Dict[str, Any]:
        self.proc.stdin.write(json.dumps(msg) + "\n")
        self.proc.stdin.flush()
        line = self.proc.stdout.readline()
        while line and not line.startswith("{"):  # LeRobot prints while loading
            line = self.proc.stdout.readline()
        if not line:
            raise RuntimeError("the torch worker died")
        return json.loads(line)

    def close(self) -> None:
        self.proc.stdin.close()
        self.proc.wait(30)


# ------------------------------------------------------------ native side
def measure(checkpoint: str, rounds: int, iters: int) -> Dict[str, Any]:
    from .. import _core, method
    from ..policies.checkpoints import load_panet

    model = _core.LeRobotPolicy.load(checkpoint)
    state_dim, env_dim = model.obs_dims
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(8, model.n_obs_steps, state_dim + env_dim)).astype(np.float32)
    noise = rng.standard_normal((8, model.horizon, model.action_dim)).astype(np.float32)
    panet = load_panet(SUITE, "full")
    target = np.asarray(panet.predict(obs[:, :panet.n_obs_steps].astype(np.float64), ["put the bowl on the plate"] * 8))
    target = target[:, 0] if target.shape[1] == 1 else target  # the paper's single prediction: B x C
    g = method.Guidance(eta=0.05, temperature=0.5)
    torch_side = _Torch(checkpoint)
    try:
        info = torch_side.ask(cmd="setup", obs=obs.tolist(), noise=noise.tolist())

        def native(b: int, sampler: str, guided: bool) -> Any:
            kw = dict(guidance=g, target=target[:b], prev_width=np.full(b, 0.04)) if guided else {}
            return model.sample_chunk(obs[:b].astype(np.float64), sampler=sampler, steps=STEPS[sampler], seed=0,
                                      noise=noise[:b].astype(np.float64), **kw)[0]

        agree = {}
        for b in (1, 8):  # DDIM is deterministic: the same chunk on both sides
            theirs = np.asarray(torch_side.ask(cmd="chunk", b=b, sampler="ddim")["chunk"])
            agree[b] = float(np.abs(native(b, "ddim", False) - theirs).max())
        times: Dict[str, List[float]] = {}
        for _ in range(rounds):
            for b, s in CELLS:
                n = iters if s == "ddim" else max(1, iters // 5)
                times.setdefault(f"torch {s} {b}", []).extend(torch_side.ask(cmd="time", b=b, sampler=s, iters=n)["ms"])
                for _ in range(n):  # unguided and guided alternated call by call
                    times.setdefault(f"native {s} {b}", []).extend(_calls_ms(lambda: native(b, s, False), 1))
                    times.setdefault(f"guided {s} {b}", []).extend(_calls_ms(lambda: native(b, s, True), 1))
    finally:
        torch_side.close()
    return {"times": times, "agree": agree, "parameters": info["parameters"], "torch": info["torch"]}


def report(m: Dict[str, Any], checkpoint: str, rounds: int, iters: int) -> str:
    best = {k: float(np.median(v)) for k, v in m["times"].items()}
    checkpoint = os.path.relpath(checkpoint) if Path(checkpoint).resolve().is_relative_to(Path.cwd()) else checkpoint
    lines = [
        "# LeRobot DiffusionPolicy: native (candle) vs LeRobot's torch, per chunk", "",
        f"`RAYON_NUM_THREADS=1 python -m prigo_harness bench-lerobot-native --lerobot {checkpoint} --rounds {rounds} "
        f"--iters {iters}` ({platform.processor() or platform.machine()}, {os.cpu_count()} cores shared with other jobs; "
        f"native on RAYON_NUM_THREADS={os.environ.get('RAYON_NUM_THREADS')}, torch {m['torch']} with "
        f"set_num_threads(1) in the policy environment). The checkpoint has {m['parameters']:,} parameters, H = 16. "
        f"Medians of every call over {rounds} rounds ({iters} chunks per DDIM cell and round, {max(1, iters // 5)} per DDPM "
        "cell), torch and native interleaved cell by cell, native guided and unguided call by call. torch: LeRobot's `generate_actions` path "
        "(preprocessor, `conditional_sample`, postprocessor); native: `_core.LeRobotPolicy.sample_chunk` "
        "(normalisation, the core's loop, unnormalisation). Guided: eta 0.05 toward the reference libero_goal "
        "PANet's prediction.", "",
        "| sampler | B | torch ms | native ms | torch / native | native guided ms | guided / unguided |",
        "|---|---|---|---|---|---|---|",
    ]
    for b, s in CELLS:
        t, n, g = best[f"torch {s} {b}"], best[f"native {s} {b}"], best[f"guided {s} {b}"]
        lines.append(f"| {s.upper()}-{STEPS[s]} | {b} | {t:.2f} | {n:.2f} | {t / n:.2f} | {g:.2f} | {g / n:.3f} |")
    lines += ["", "Goals (issue 14): torch / native >= 3 at B = 1; guided / unguided <= 1.05 natively. "
              f"DDIM-10 chunks of the two sides agree within {m['agree'][1]:.1e} (B = 1) and {m['agree'][8]:.1e} (B = 8), "
              "physical units."]
    return "\n".join(lines) + "\n"


def main(argv: Optional[Sequence[str]] = None) -> int:
    ap = command_parser("bench-lerobot-native", __doc__.split("\n\n")[0])
    ap.add_argument("--lerobot", default=str(DEFAULT), help="a LeRobot DiffusionPolicy from_pretrained folder")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--iters", type=int, default=10, help="chunks per DDIM-10 cell and round (DDPM-100: a fifth)")
    ap.add_argument("--out", default="results/bench/lerobot_native.md")
    ap.add_argument("--torch-worker", metavar="DIR", help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.torch_worker:
        _torch_worker(a.torch_worker)
        return 0
    os.environ.setdefault("RAYON_NUM_THREADS", "1")  # before the first candle op starts rayon's pool
    m = measure(a.lerobot, a.rounds, a.iters)
    text = report(m, a.lerobot, a.rounds, a.iters)
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    Path(a.out).write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
