"""Guidance profiles: per-policy guidance settings in a TOML file, one
``[guidance.POLICY]`` table of :class:`~prigo_harness.run.config.GuidanceSettings` keys
per policy. ``calibrate`` writes one (:func:`write_guidance_profile`);
``run --guidance-profile FILE`` reads it (:func:`read_guidance_profile`, through
:func:`prigo_harness.run.config.load`), and the values are type-checked there like every
other guidance value.

Example:
    >>> import tempfile, pathlib
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "profile.toml"
    >>> write_guidance_profile(path, {"fp": {"eta": 0.1, "window": (0.0, 1.0), "clip_grad_norm": None}}, ["made by hand"])
    >>> read_guidance_profile(str(path))
    {'fp': {'eta': 0.1, 'window': [0.0, 1.0], 'clip_grad_norm': 'none'}}
"""

from __future__ import annotations

import json
import os
import tomllib
from pathlib import Path
from typing import Any, Dict, Iterable, Mapping

from ..errors import ConfigError


def read_guidance_profile(path: str) -> Dict[str, Dict[str, Any]]:
    """Policy -> its guidance settings, from the file at ``path``. A missing file, bad TOML
    or anything but ``[guidance.POLICY]`` tables is a ConfigError."""
    try:
        with open(path, "rb") as f:
            raw = tomllib.load(f)
    except OSError as e:
        raise ConfigError(f"guidance profile {path}: {e.strerror or e}") from None
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"guidance profile {path}: not TOML ({e})") from None
    extra = sorted(set(raw) - {"guidance"})
    tables = raw.get("guidance", {})
    if extra or not isinstance(tables, dict) or not all(isinstance(v, dict) for v in tables.values()):
        raise ConfigError(f"guidance profile {path}: expected only [guidance.POLICY] tables, got {extra or sorted(tables)}")
    return tables


def toml_value(v: Any) -> str:
    """One value as TOML (None as ``"none"``, which the config reads back as None)."""
    if v is None:
        return '"none"'
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    raise ConfigError(f"a guidance value TOML cannot hold: {v!r}")


def write_guidance_profile(path: Path, settings: Mapping[str, Mapping[str, Any]], comments: Iterable[str] = ()) -> None:
    """Writes ``settings`` (policy -> GuidanceSettings keys) atomically, ``comments``
    first as ``#`` lines."""
    lines = [f"# {c}" for c in comments]
    for policy, table in settings.items():
        lines += ["", f"[guidance.{policy}]"] + [f"{k} = {toml_value(v)}" for k, v in table.items()]
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text("\n".join(lines) + "\n")
    os.replace(tmp, path)


def update_guidance_profile(path: Path, settings: Mapping[str, Mapping[str, Any]], comments: Iterable[str] = ()) -> None:
    """Replaces (or adds) ``settings``' tables in the profile at ``path`` (made if
    missing), keeping its other tables and its ``#`` lines, then ``comments``: one file
    holds the calibrations of several policy kinds (``calibrate --update-profile``)."""
    path = Path(path)
    old: Dict[str, Dict[str, Any]] = {}
    kept: list = []
    if path.exists():
        old = read_guidance_profile(str(path))
        kept = [line[1:].strip() for line in path.read_text().splitlines() if line.startswith("#")]
    write_guidance_profile(path, {**old, **settings}, [*kept, *comments])


__all__ = ["read_guidance_profile", "write_guidance_profile", "update_guidance_profile", "toml_value"]
