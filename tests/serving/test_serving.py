"""The policy server as a trust boundary, and RemotePolicy against it: a real server
process in the policy environment (.venv-policy) serving a random-init tiny LeRobot DP.

Bad input (malformed, text, oversized, wrong shapes and dtypes, lying buffers, wrong
token, a hung server) gets an error reply or a typed ServerError, never a crash: after
each the same server still answers."""

import os
import signal

import msgpack
import numpy as np
import pytest
import policy_env
from policy_env import tiny_lerobot  # noqa: F401  (a fixture)
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

from prigo_harness import method
from prigo_harness.errors import ConfigError, ProtocolError, ServerError
from prigo_harness.serving import protocol
from prigo_harness.serving.client import RemotePolicy
from prigo_harness.serving.observation import features

pytestmark = pytest.mark.skipif(not policy_env.available(), reason=policy_env.SKIP_REASON)

OBS = {"robot0_eef_pos": np.array([0.1, 0.0, 1.0]), "robot0_eef_quat": np.array([0, 0, 0, 1.0]),
       "robot0_gripper_qpos": np.array([0.04, -0.04]), "object_state": np.linspace(-1, 1, 20)}
NOISE = np.random.default_rng(0).standard_normal((16, 7)).astype(np.float32)


@pytest.fixture(scope="module")
def server(tiny_lerobot):  # noqa: F811
    with policy_env.serve("--lerobot", str(tiny_lerobot), "--max-message-bytes", "8192") as (proc, url):
        yield proc, url


def raw(url):
    return connect(url, proxy=None, max_size=None, compression=None, ping_interval=None, legacy=True)


def ask(ws, payload):
    ws.send(payload)
    return msgpack.unpackb(ws.recv(timeout=30), raw=False)


def assert_alive(url):
    with raw(url) as ws:
        assert ask(ws, protocol.encode({"type": "hello"}))["type"] == "hello"


def test_chunks_are_deterministic_and_guidance_moves_them(server):
    _, url = server
    p = RemotePolicy(url)
    assert p.horizon == 16 and p.action_dim == 7 and p.identity["policy"] == "lerobot/diffusion"
    assert p.identity["versions"]["lerobot"] == "0.4.4" and len(p.identity["weights_sha256"]) == 64
    p.reset(OBS)
    a, stats = p.sample_chunk(OBS, "open the drawer", NOISE, seed=3)
    assert a.shape == (15, 7) and stats == {}  # from the current observation on (n_obs_steps 2)
    twin = p.fork()
    twin.reset(OBS)
    b, _ = twin.sample_chunk(OBS, "open the drawer", NOISE, seed=3)
    np.testing.assert_array_equal(a, b)  # same noise and seed: the same chunk (paired arms)
    target = np.tile(np.eye(8)[3], (16, 1)) * 0.9 + 0.1 / 8
    g, gstats = twin.sample_chunk(OBS, "open the drawer", NOISE, seed=3, guidance=method.Guidance(eta=0.5), target=target)
    assert np.abs(g - a).max() > 1e-3 and gstats["loss_before"].shape == (10, 1)
    assert np.all(gstats["loss_after"] <= gstats["loss_before"] + 1e-9)


def test_malformed_and_text_frames_get_error_replies(server):
    _, url = server
    with raw(url) as ws:
        for payload, says in [(b"\xc1", "not a msgpack message"), (msgpack.packb([1, 2]), "must be a map"),
                              (msgpack.packb({"type": 3}), "must be a map"), ("hello", "text frame"),
                              (protocol.encode({"type": "launch"}), "unknown message type"),
                              (protocol.encode({"type": "chunk"}), "send reset before")]:
            reply = ask(ws, payload)
            assert reply["type"] == "error" and reply["error"] == "ProtocolError" and says in reply["message"], reply
        assert ask(ws, protocol.encode({"type": "hello"}))["type"] == "hello"  # the connection goes on


def test_lying_arrays_and_object_dtypes_are_refused(server):
    _, url = server
    p = RemotePolicy(url)
    p.reset(OBS)
    good = {"type": "chunk", "observed": [], "obs": features(OBS, p.spec), "instruction": "x", "seed": 1, "prev_width": 1.0}
    for nd, says in [({"__nd__": True, "dtype": "|O", "shape": [16, 7], "data": b"\0" * 8}, "dtype must be one of"),
                     ({"__nd__": True, "dtype": "<f4", "shape": [16, 7], "data": b"\0" * 8}, "needs 448 bytes"),
                     ({"__nd__": True, "dtype": "<f4", "shape": [1] * 9, "data": b"\0" * 4}, "shape must be"),
                     (NOISE[:15], "must have shape (16, 7)"), (NOISE.astype(np.int64), "must be a float array"),
                     (np.full((16, 7), np.nan, np.float32), "NaN")]:
        with pytest.raises(ProtocolError, match=r"policy server: .*" + says.replace("(", r"\(").replace(")", r"\)")):
            p._request({**good, "noise": nd})
    with pytest.raises(ProtocolError, match="must map exactly"):
        p._request({**good, "noise": NOISE, "obs": {"observation.state": np.zeros(9, np.float32)}})
    with pytest.raises(ProtocolError, match=r"observation.state\]' must have shape \(9,\)"):
        p._request({**good, "noise": NOISE, "obs": {**good["obs"], "observation.state": np.zeros(8, np.float32)}})
    with pytest.raises(ConfigError, match="bad Guidance state"):
        p._request({**good, "noise": NOISE, "guidance": "{not json"})
    g = method.Guidance().__reduce__()[1][0]
    with pytest.raises(ProtocolError, match=r"'target' must have shape \(16, 8\) or \(8,\)"):
        p._request({**good, "noise": NOISE, "guidance": g, "target": np.zeros((16, 6))})
    with pytest.raises(ProtocolError, match="'seed' must be int"):
        p._request({**good, "noise": NOISE, "seed": "1"})
    assert p.sample_chunk(OBS, "x", NOISE, seed=1)[0].shape == (15, 7)  # the session is still usable


def test_oversized_messages(server):
    _, url = server
    with raw(url) as ws:
        reply = ask(ws, protocol.encode({"type": "hello", "pad": b"\0" * 9000}))  # over the 8192 limit
        assert reply["type"] == "error" and "exceeds the limit of 8192" in reply["message"]
        ws.send(protocol.encode({"type": "hello", "pad": b"\0" * 20000}))  # over the WebSocket frame limit
        with pytest.raises(ConnectionClosed) as e:
            ws.recv(timeout=30)
        assert e.value.rcvd.code == 1009  # message too big
    assert_alive(url)


def test_token_is_required_off_loopback_and_checked(tiny_lerobot):  # noqa: F811
    out = policy_env.subprocess.run([str(policy_env.PYTHON), "-m", "prigo_harness", "serve", "--lerobot", str(tiny_lerobot),
                                     "--host", "0.0.0.0", "--port", "0"], capture_output=True, text=True,
                                    env={k: v for k, v in policy_env.ENV.items() if k != "PRIGO_SERVER_TOKEN"}, timeout=120)
    assert out.returncode == 2 and "needs a token: set PRIGO_SERVER_TOKEN" in out.stderr
    with policy_env.serve("--lerobot", str(tiny_lerobot), env={"PRIGO_SERVER_TOKEN": "s3cret"}) as (_, url):
        for token in ("", "wrong"):  # none, and a wrong one
            with pytest.raises(ServerError, match="the token was refused"):
                RemotePolicy(url, token=token)
        assert RemotePolicy(url, token="s3cret").horizon == 16


def test_a_hung_server_times_out_and_a_dead_one_is_a_server_error(tiny_lerobot):  # noqa: F811
    with policy_env.serve("--lerobot", str(tiny_lerobot)) as (proc, url):
        p = RemotePolicy(url, timeout_s=1.0)
        p.reset(OBS)
        os.kill(proc.pid, signal.SIGSTOP)
        try:
            with pytest.raises(ServerError, match="did not answer a chunk request within 1 s"):
                p.sample_chunk(OBS, "x", NOISE, seed=1)
        finally:
            os.kill(proc.pid, signal.SIGCONT)
        p.reset(OBS)  # reconnects: a new session
        assert p.sample_chunk(OBS, "x", NOISE, seed=1)[0].shape == (15, 7)
        proc.kill()
        proc.wait(10)
        with pytest.raises(ServerError, match="closed the connection during a chunk request"):
            p.sample_chunk(OBS, "x", NOISE, seed=1)
        with pytest.raises(ServerError, match="cannot be reached"):
            RemotePolicy(url)
