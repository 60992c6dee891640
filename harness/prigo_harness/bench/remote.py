"""Benchmark of a served LeRobot DiffusionPolicy (`python -m prigo_harness bench-remote
--lerobot DIR`, run in the policy environment ``.venv-policy``), written to
``results/bench/remote.md``.

Per chunk (B = 1, H = 16, the checkpoint's sampler), side by side in one run, round by
round interleaved so every variant sees the same load: the LeRobot DP in torch
in-process (:class:`~prigo_harness.policies.protocols.SamplingPolicyAdapter` over
:class:`~prigo_harness.serving.lerobot_policy.LeRobotDiffusion`) and the same call
through a server subprocess (``serve``, over loopback), each unguided and guided (eta
0.05 toward the reference libero_goal PANet's prediction); and the native candle DP of
libero_goal (DDIM-10) unguided and guided. Each figure is the best (minimum) of the
rounds' means, the estimate least disturbed by other load. torch and the native nets
run on one thread (``--threads``), the server too.
"""

from __future__ import annotations

import os
import platform
import subprocess
import sys
from pathlib import Path
from typing import Dict, List, Optional, Sequence

import numpy as np

from .. import method
from ..cli import command_parser
from ..policies.checkpoints import load_panet
from ..policies.factory import make_policy
from ..policies.protocols import SamplingPolicyAdapter
from ..serving.client import RemotePolicy
from ..serving.observation import ENV_STATE, STATE
from ..vocabulary import camera_key
from .timing import interleaved_ms, mean_ms

SUITE = "libero_goal"


def _server(lerobot: str, threads: int) -> tuple:
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "OMP_NUM_THREADS": str(threads)}
    proc = subprocess.Popen([sys.executable, "-m", "prigo_harness", "serve", "--lerobot", lerobot, "--port", "0",
                             "--threads", str(threads)], stdout=subprocess.PIPE, text=True, env=env)
    line = proc.stdout.readline()
    while line and not line.startswith("serving "):
        line = proc.stdout.readline()
    if not line:
        raise RuntimeError("the server did not start")
    return proc, line.split(" on ")[-1].strip()


def measure(lerobot: str, rounds: int, iters: int, threads: int) -> Dict[str, List[float]]:
    import torch

    from ..serving.lerobot_policy import LeRobotDiffusion

    torch.set_num_threads(threads)
    local = SamplingPolicyAdapter(LeRobotDiffusion.load(lerobot))
    spec = local.policy.observation_spec
    rng = np.random.default_rng(0)
    obs = {STATE: rng.normal(size=spec[STATE]).astype(np.float32), ENV_STATE: rng.normal(size=spec[ENV_STATE]).astype(np.float32)}
    env_obs = {"robot0_eef_pos": obs[STATE][:3], "robot0_eef_quat": obs[STATE][3:7], "robot0_gripper_qpos": obs[STATE][7:9],
               "object_state": obs[ENV_STATE]}
    panet = load_panet(SUITE, "full")
    state = np.concatenate([obs[STATE], obs[ENV_STATE]]).astype(np.float64)
    target = np.asarray(panet.predict(np.tile(state, (1, panet.n_obs_steps, 1)), ["put the bowl on the plate"]))[0]
    target = target[0] if target.shape[0] == 1 else target  # the paper's single prediction: C values
    g = method.Guidance(eta=0.05, temperature=0.5)
    noise = rng.standard_normal((16, 7)).astype(np.float32)
    native = make_policy(SUITE, "dp", dp_sampler="ddim")  # DDIM-10, the served DP's schedule
    native.history.reset(env_obs)
    proc, url = _server(lerobot, threads)
    try:
        remote = RemotePolicy(url)
        local.reset(obs)
        remote.reset(env_obs)
        calls = {
            "in-process": lambda: local.sample_chunk(obs, "", noise, 0),
            "in-process guided": lambda: local.sample_chunk(obs, "", noise, 0, guidance=g, target=target, prev_width=1.0),
            "server": lambda: remote.sample_chunk(env_obs, "", noise, 0),
            "server guided": lambda: remote.sample_chunk(env_obs, "", noise, 0, guidance=g, target=target, prev_width=1.0),
            "native DP": lambda: native.sample_chunk(env_obs, "", noise, 0),
            "native DP guided": lambda: native.sample_chunk(env_obs, "", noise, 0, guidance=g, target=target, prev_width=1.0),
        }
        for fn in calls.values():  # warm-up
            fn()
        out: Dict[str, List[float]] = {k: [] for k in calls}
        served: List[float] = []  # the server's own time per chunk (its reply's server_ms)

        def guided_served() -> None:
            calls["server guided"]()
            served.append(remote.last_server_ms)

        timed = {**calls, "server guided": guided_served}
        for _ in range(rounds):
            for k, fn in timed.items():
                out[k].append(mean_ms(fn, iters))
            out.setdefault("_server_ms", []).append(float(np.mean(served[-iters:])))
        out["_params"] = [float(local.policy.identity()["parameters"])]
        return out
    finally:
        proc.kill()
        proc.wait(10)


def report(t: Dict[str, List[float]], lerobot: str, rounds: int, iters: int, threads: int) -> str:
    b = {k: min(v) for k, v in t.items() if not k.startswith("_")}
    r = lambda a, c: b[a] / b[c]  # noqa: E731
    lines = [
        "# Served LeRobot DiffusionPolicy: cost per chunk", "",
        f"`python -m prigo_harness bench-remote --lerobot {lerobot} --rounds {rounds} --iters {iters}` "
        f"(policy environment; {platform.processor() or platform.machine()}, {os.cpu_count()} cores shared, "
        f"torch and the native nets on {threads} thread). B = 1, H = 16, DDIM-10 for every policy; best of "
        f"{rounds} rounds of {iters} chunks, the variants interleaved round by round. Guided: eta 0.05 toward the "
        "reference libero_goal PANet's prediction.", "",
        "| policy | unguided ms | guided ms | guided / unguided |", "|---|---|---|---|",
    ]
    for name, key in (("LeRobot DP, torch, in-process", "in-process"), ("LeRobot DP, torch, through the server", "server"),
                      ("native candle DP (libero_goal dp)", "native DP")):
        lines.append(f"| {name} | {b[key]:.2f} | {b[key + ' guided']:.2f} | {r(key + ' guided', key):.3f} |")
    lines += [
        "", "| ratio | measured | goal |", "|---|---|---|",
        f"| server / in-process (unguided) | {r('server', 'in-process'):.3f} | <= 1.10 |",
        f"| server / in-process (guided) | {r('server guided', 'in-process guided'):.3f} | <= 1.10 |",
        f"| guided / unguided through the server | {r('server guided', 'server'):.3f} | <= 1.05 |",
        f"| LeRobot DP in-process / native candle DP | {r('in-process', 'native DP'):.3f} | (comparison) |", "",
        f"The LeRobot DP has {int(t['_params'][0]):,} parameters (the native DP 1.3 M). Of a guided chunk through "
        f"the server, the server itself spends {min(t['_server_ms']):.2f} ms (best round's mean of its replies' "
        "`server_ms`: observation queue, torch U-Net, the core's loop and guidance); the rest is msgpack, the "
        "loopback WebSocket and the client. Ratios within a few percent of 1 are within the round-to-round noise "
        "of a shared machine (the in-process guided / unguided pair, whose true ratio is just above 1, shows its size).",
    ]
    return "\n".join(lines) + "\n"


def measure_vision(checkpoint: str, rounds: int, iters: int, threads: int) -> Dict[str, List[float]]:
    """A vision DP per chunk (B = 1, unguided) in-process and through the server, its
    images as the cameras render them; and the chunk request's size and the protocol's
    encode + decode of it (the copies an image makes on the way)."""
    import torch

    from ..serving import protocol
    from ..serving.lerobot_policy import LeRobotDiffusion
    from ..serving.observation import IMAGES, features

    torch.set_num_threads(threads)
    local = SamplingPolicyAdapter(LeRobotDiffusion.load(checkpoint))
    spec = local.policy.observation_spec
    rng = np.random.default_rng(0)
    env_obs = {"robot0_eef_pos": rng.normal(size=3), "robot0_eef_quat": np.array([0.0, 0.0, 0.0, 1.0]),
               "robot0_gripper_qpos": rng.normal(size=2) * 0.01, "object_state": rng.normal(size=24)}
    for k, cam in IMAGES.items():
        if k in spec:
            n = spec[k][1]
            env_obs[camera_key(cam)] = rng.integers(0, 256, (n, n, 3), dtype=np.uint8)
    obs = features(env_obs, spec)
    noise = rng.standard_normal((local.horizon, local.action_dim)).astype(np.float32)
    request = {"type": "chunk", "observed": [obs] * max(1, local.policy.n_obs_steps - 1), "obs": obs, "instruction": "",
               "noise": noise, "seed": 0, "guidance": None, "target": None, "prev_width": 1.0}
    wire = protocol.encode(request)
    proc, url = _server(checkpoint, threads)
    try:
        remote = RemotePolicy(url)
        local.reset(obs)
        remote.reset(env_obs)
        calls = {"in-process": lambda: local.sample_chunk(obs, "", noise, 0),
                 "server": lambda: remote.sample_chunk(env_obs, "", noise, 0),
                 "encode + decode": lambda: protocol.decode(protocol.encode(request), 1 << 26)}
        for fn in calls.values():
            fn()
        out = interleaved_ms(calls, iters, rounds)
        out["_bytes"] = [float(len(wire))]
        out["_images"] = [float(sum(1 for k in spec if k in IMAGES)), float(next(spec[k][1] for k in spec if k in IMAGES))]
        return out
    finally:
        proc.kill()
        proc.wait(10)


def vision_report(t: Dict[str, List[float]], checkpoint: str, rounds: int, iters: int, threads: int) -> str:
    b = {k: min(v) for k, v in t.items() if not k.startswith("_")}
    cams, size = int(t["_images"][0]), int(t["_images"][1])
    return "\n".join([
        "# Served vision DiffusionPolicy: images over the socket", "",
        f"`python -m prigo_harness bench-remote --vision {checkpoint} --rounds {rounds} --iters {iters}` (policy "
        f"environment; {platform.processor() or platform.machine()}, {os.cpu_count()} cores shared, torch on {threads} "
        f"thread). B = 1, unguided, {cams} camera(s) at {size} px; best of {rounds} rounds of {iters}, interleaved.", "",
        "| | ms per chunk |", "|---|---|",
        f"| in-process (SamplingPolicyAdapter over LeRobotDiffusion) | {b['in-process']:.2f} |",
        f"| through the server (loopback WebSocket) | {b['server']:.2f} |",
        f"| the chunk request's msgpack encode + decode alone | {b['encode + decode']:.3f} |", "",
        f"server / in-process: {b['server'] / b['in-process']:.3f}. A chunk request with its observation history is "
        f"{int(t['_bytes'][0]):,} bytes. An image is encoded from its own buffer (msgpack's one copy into the frame) "
        "and decoded in place over the frame's bytes (`serving/protocol.py`); the server turns it into the policy's "
        "input with LeRobot's own preprocessing.", "",
    ])


def main(argv: Optional[Sequence[str]] = None) -> int:
    ap = command_parser("bench-remote", __doc__.split("\n\n")[0])
    ap.add_argument("--lerobot", help="a LeRobot DiffusionPolicy from_pretrained folder (state policy)")
    ap.add_argument("--vision", help="a vision DiffusionPolicy folder: measure images over the socket instead")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--iters", type=int, default=40)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--out", help="default results/bench/remote.md (remote_images.md with --vision)")
    a = ap.parse_args(argv)
    if bool(a.lerobot) == bool(a.vision):
        ap.error("give --lerobot DIR or --vision DIR")
    if a.vision:
        a.out = a.out or "results/bench/remote_images.md"
        text = vision_report(measure_vision(a.vision, a.rounds, a.iters, a.threads), a.vision, a.rounds, a.iters, a.threads)
    else:
        a.out = a.out or "results/bench/remote.md"
        text = report(measure(a.lerobot, a.rounds, a.iters, a.threads), a.lerobot, a.rounds, a.iters, a.threads)
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    Path(a.out).write_text(text)
    print(text)
    return 0
