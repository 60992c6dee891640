"""Benchmark of the core (`python -m prigo_harness bench-core`), written to
``results/bench/core.md``. Every ratio compares figures measured side by side in this
one run, interleaved round by round; each figure is the best (minimum) round, the
estimate least disturbed by other load on a shared machine.

1. loss + gradient, B in {1, 8, 64}, H = 16, A = 7: the Rust core through the bindings
   and in pure Rust (``cargo bench``, when cargo is on PATH) against the vectorized
   numpy implementation of the same math (:mod:`prigo_harness.reference`);
2. 100-step DDPM over a Python callback running a fixed small numpy MLP: guided against
   unguided wall time;
3. the Rust-side cost of one denoising step, callback work excluded;
4. how often the soft argmax agrees with the hard label, for both score variants.

Run it as ``OPENBLAS_NUM_THREADS=1 python -m prigo_harness bench-core`` on an otherwise
idle machine: the MLP's small matmuls gain nothing from BLAS threads and lose a lot when
another process holds the cores.
"""

from __future__ import annotations

import json
import os
import platform
import shutil
import subprocess
import time
from pathlib import Path
from typing import Callable, Dict, List

import numpy as np

from .. import _core, method
from ..cli import command_parser
from ..reference import paper_loss_grad
from ..vocabulary import CLASS_NAMES, TAXONOMIES
from .timing import interleaved_ms

H, A, C = 16, 7, len(CLASS_NAMES)


def _interleaved(fns: Dict[str, Callable[[], object]], iters: int, rounds: int) -> Dict[str, float]:
    """Best-round mean microseconds per call of each function, alternating them round by round."""
    return {k: 1e3 * min(v) for k, v in interleaved_ms(fns, iters, rounds).items()}


class NumpyMLP:
    """A fixed small MLP denoiser (112 + 16 -> 256 -> 256 -> 112, tanh), float32."""

    def __init__(self, seed: int = 0) -> None:
        rng = np.random.default_rng(seed)
        d = H * A
        self.w1 = (rng.normal(size=(d + 16, 256)) / np.sqrt(d + 16)).astype(np.float32)
        self.w2 = (rng.normal(size=(256, 256)) / 16).astype(np.float32)
        self.w3 = (rng.normal(size=(256, d)) / 16).astype(np.float32)
        self.freqs = np.exp(-np.arange(8) * 0.7).astype(np.float32)

    def __call__(self, x: np.ndarray, t: float) -> np.ndarray:
        b = x.shape[0]
        emb = np.concatenate([np.sin(t * self.freqs), np.cos(t * self.freqs)])
        h = np.concatenate([x.reshape(b, -1), np.broadcast_to(emb, (b, 16))], axis=1)
        h = np.tanh(h @ self.w1)
        h = np.tanh(h @ self.w2)
        return (0.1 * (h @ self.w3)).reshape(x.shape)


def bench_loss(rounds: int) -> List[dict]:
    rng = np.random.default_rng(0)
    layout = method.ActionLayout()
    rows = []
    for b in (1, 8, 64):
        chunk = rng.normal(size=(b, H, A)) * 0.3
        target = rng.dirichlet(np.ones(C), size=(b, H))
        prev = rng.uniform(size=b)
        iters = max(20, 4000 // b)
        r = _interleaved(
            {
                "rust": lambda: _core.guidance_loss_grad(
                    chunk, target, prev_width=prev, temperature=1.0, layout=layout, taxonomy="full", scores="paper"
                ),
                "numpy": lambda: paper_loss_grad(chunk, target, prev, 1.0),
            },
            iters,
            rounds,
        )
        rows.append({"B": b, "rust_us": r["rust"], "numpy_us": r["numpy"], "ratio": r["numpy"] / r["rust"]})
    return rows


def bench_ddpm(rounds: int) -> List[dict]:
    rows = []
    mlp = NumpyMLP()
    sampler = method.Sampler.ddpm()
    rng = np.random.default_rng(1)
    for b in (1, 8):
        target = rng.dirichlet(np.ones(C), size=(b, H))
        full = method.Guidance(eta=0.05, temperature=1.0)  # the temperature the committed figures used
        lean = method.Guidance(eta=0.05, temperature=1.0, track_loss_after=False)
        kw = dict(batch=b, horizon=H, action_dim=A, seed=0)
        r = _interleaved(
            {
                "unguided": lambda: sampler.sample(mlp, **kw),
                "guided": lambda: sampler.sample(mlp, **kw, guidance=full, target=target, prev_width=0.5),
                "guided_lean": lambda: sampler.sample(mlp, **kw, guidance=lean, target=target, prev_width=0.5),
            },
            3,
            rounds,
        )
        x = np.zeros((b, H, A), np.float32)
        cb = _interleaved({"mlp": lambda: mlp(x, 50.0)}, 100, rounds)["mlp"]
        rows.append(
            {
                "B": b,
                "unguided_ms": r["unguided"] / 1e3,
                "guided_ms": r["guided"] / 1e3,
                "guided_lean_ms": r["guided_lean"] / 1e3,
                "ratio": r["guided"] / r["unguided"],
                "ratio_lean": r["guided_lean"] / r["unguided"],
                "callback_us": cb,
            }
        )
    return rows


def bench_step_overhead(rounds: int) -> dict:
    """Sampling with an identity callback minus the same callback called directly."""
    sampler = method.Sampler.ddpm()
    target = np.full((1, H, C), 1 / C)
    g = method.Guidance(eta=0.05, temperature=1.0)
    x = np.zeros((1, H, A), np.float32)

    def ident(s, t):
        return s

    kw = dict(batch=1, horizon=H, action_dim=A, seed=0)
    r = _interleaved(
        {
            "unguided": lambda: sampler.sample(ident, **kw),
            "guided": lambda: sampler.sample(ident, **kw, guidance=g, target=target, prev_width=0.5),
            "callbacks": lambda: [ident(x, 1.0) for _ in range(100)],
        },
        20,
        rounds,
    )
    return {
        "unguided_us": (r["unguided"] - r["callbacks"]) / 100,
        "guided_us": (r["guided"] - r["callbacks"]) / 100,
    }


def agreement() -> List[dict]:
    rows = []
    thr = dict(trans=0.2, rot=0.15, grip=0.1)
    for scores in ("paper", "calibrated"):
        for tax in TAXONOMIES:
            vals = [
                method.label_agreement(**thr, layout=method.ActionLayout(), taxonomy=tax, scores=scores, temperature=t, n=20000)
                for t in (0.1, 1.0)
            ]
            rows.append({"scores": scores, "taxonomy": tax, "T=0.1": vals[0], "T=1": vals[1]})
    return rows


def pure_rust() -> dict | None:
    """Runs the pure-Rust bench (`cargo bench -p prigo-core --bench core`) if cargo exists."""
    if shutil.which("cargo") is None or not Path("Cargo.toml").exists():
        return None
    out = subprocess.run(
        ["cargo", "bench", "--quiet", "-p", "prigo-core", "--bench", "core"], capture_output=True, text=True, check=False
    )
    lines = [ln for ln in out.stdout.splitlines() if ln.startswith("{")]
    return json.loads(lines[-1]) if out.returncode == 0 and lines else None


def render(loss, ddpm, step, agree, rust, seconds) -> str:
    cpu = next((ln.split(":", 1)[1].strip() for ln in Path("/proc/cpuinfo").read_text().splitlines() if ln.startswith("model name")), platform.processor()) if Path("/proc/cpuinfo").exists() else platform.processor()
    out = [
        "# Core benchmark",
        "",
        f"Command: `python -m prigo_harness bench-core` ({time.strftime('%Y-%m-%d')}, {os.cpu_count()} cores, {cpu}, "
        f"numpy {np.__version__}, prigo {_core.__version__}; {seconds:.0f} s, OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS', 'unset')}). Best of interleaved rounds.",
        "",
        "## 1. Loss + gradient (H = 16, A = 7, paper scores, full taxonomy)",
        "",
        "| B | Rust via bindings (us) | pure Rust (us) | numpy (us) | numpy / bindings | numpy / pure Rust |",
        "|---|---|---|---|---|---|",
    ]
    for r in loss:
        pr = rust["loss_grad_us"][str(r["B"])] if rust else float("nan")
        out.append(
            f"| {r['B']} | {r['rust_us']:.2f} | {pr:.2f} | {r['numpy_us']:.1f} | {r['ratio']:.1f}x | {r['numpy_us'] / pr:.1f}x |"
        )
    out += [
        "",
        "## 2. 100-step DDPM over a Python numpy-MLP denoiser: guided / unguided",
        "",
        "| B | MLP call (us) | unguided (ms) | guided (ms) | ratio | guided, no loss_after (ms) | ratio |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in ddpm:
        out.append(
            f"| {r['B']} | {r['callback_us']:.1f} | {r['unguided_ms']:.2f} | {r['guided_ms']:.2f} | {r['ratio']:.3f} | "
            f"{r['guided_lean_ms']:.2f} | {r['ratio_lean']:.3f} |"
        )
    out += [
        "",
        "## 3. Rust-side cost per denoising step, callback work excluded (B = 1)",
        "",
        "Through the bindings (array hand-over to Python included): "
        f"unguided {step['unguided_us']:.2f} us, guided {step['guided_us']:.2f} us per step.",
    ]
    if rust:
        d = rust["ddpm_step_us"]
        out.append(
            f"Pure Rust, no-op native denoiser: unguided {d['unguided']:.2f} us, guided {d['guided']:.2f} us "
            f"(without loss_after {d['guided_no_loss_after']:.2f} us)."
        )
    out += [
        "",
        "## 4. Soft argmax vs hard label (random actions >= 10% from every threshold)",
        "",
        "| scores | taxonomy | T = 0.1 | T = 1 |",
        "|---|---|---|---|",
    ]
    for r in agree:
        out.append(f"| {r['scores']} | {r['taxonomy']} | {100 * r['T=0.1']:.2f}% | {100 * r['T=1']:.2f}% |")
    return "\n".join(out) + "\n"


def main(argv: List[str] | None = None) -> int:
    p = command_parser("bench-core", __doc__.splitlines()[0])
    p.add_argument("--out", default="results/bench/core.md", help="Markdown file to write")
    p.add_argument("--rounds", type=int, default=15, help="interleaved rounds per figure")
    p.add_argument("--no-cargo", action="store_true", help="skip the pure-Rust cargo bench")
    a = p.parse_args(argv)
    if a.rounds < 1:
        p.error("--rounds must be >= 1")
    t0 = time.perf_counter()
    rust = None if a.no_cargo else pure_rust()
    text = render(bench_loss(a.rounds), bench_ddpm(a.rounds), bench_step_overhead(a.rounds), agreement(), rust, time.perf_counter() - t0)
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(a.out).with_suffix(".tmp")
    tmp.write_text(text)
    tmp.replace(a.out)
    print(text)
    return 0
