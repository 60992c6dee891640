"""--resume and served policies, without a server: the manifest's recorded identity must
match, the address may change (it is not hashed)."""

import pytest

from prigo_harness.errors import ConfigError, RecordsError
from prigo_harness.run.config import load
from prigo_harness.run.runner import prepare


def manifest(url, weights):
    cfg = load("quick", suites=("libero_goal",), policies=f"fp,lerobot={url}")
    ident = {"policy": "lerobot/diffusion", "weights_sha256": weights}
    return {"config": cfg.to_dict(), "config_hash": cfg.hash(),
            "checkpoints": {"libero_goal/lerobot": {"server": url, "identity": ident}, "libero_goal/fp": {"horizon": 16}}}


def test_resume_accepts_a_moved_server_and_refuses_another_policy(tmp_path):
    first = manifest("ws://127.0.0.1:8765", "aa")
    assert prepare(tmp_path, first, resume=False) == []
    moved = manifest("ws://127.0.0.1:9999", "aa")
    assert moved["config_hash"] == first["config_hash"]  # the address is not hashed
    assert prepare(tmp_path, moved, resume=True) == []
    with pytest.raises(RecordsError, match="the policy served as libero_goal/lerobot is not the one this run started with"):
        prepare(tmp_path, manifest("ws://127.0.0.1:8765", "bb"), resume=True)


def test_served_names_are_checked():
    with pytest.raises(ConfigError, match="served policies cannot be named like the reference ones"):
        load("quick", policies="dp=ws://127.0.0.1:1")
    with pytest.raises(ConfigError, match="expected distinct NAME=lerobot:DIR, NAME=ws://HOST:PORT or NAME=lerobot-server:DIR"):
        load("quick", policies="x=http://127.0.0.1:1")
    with pytest.raises(ConfigError, match="unknown policies"):
        load("quick", policies="nobody")
