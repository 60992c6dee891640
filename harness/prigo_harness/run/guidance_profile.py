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


#: The first comment line of each write (``calibrate``'s): the block it opens describes it.
WRITTEN_BY = "Guidance profile written by:"


def current_comments(kept: Iterable[str], replaced: Iterable[str]) -> list:
    """The comment lines still true once the tables ``replaced`` are rewritten: each table
    is described by the last write that chose it, so in every block a write left (from
    its ``written by`` line to the next) the ``POLICY: ...`` lines of a table a later write
    (or this one) chose again go, and a block with no table left goes whole; lines before
    the first block, and blocks that never named a table, stay."""
    head: list = []
    blocks: list = []
    for line in kept:
        if line.startswith(WRITTEN_BY):
            blocks.append([line])
        elif blocks:
            blocks[-1].append(line)
        else:
            head.append(line)
    later = set(replaced)
    out: list = []
    for block in reversed(blocks):
        names = [line.split(":", 1)[0] for line in block if _names_table(line)]
        left = [line for line in block if not (_names_table(line) and line.split(":", 1)[0] in later)]
        if not names or any(_names_table(line) for line in left):
            out = left + out
        later.update(names)
    return head + out


def _names_table(line: str) -> bool:
    """Whether a comment line is a write's ``POLICY: SETTING ...`` line (a table's name,
    lower-case letters and underscores, then a setting slug)."""
    name, sep, rest = line.partition(": ")
    return bool(sep) and name.replace("_", "").isalpha() and name.islower() and rest.startswith("g")


def update_guidance_profile(path: Path, settings: Mapping[str, Mapping[str, Any]], comments: Iterable[str] = ()) -> None:
    """Replaces (or adds) ``settings``' tables in the profile at ``path`` (made if
    missing), keeping its other tables and the ``#`` lines that still describe them
    (:func:`current_comments`), then ``comments``: one file holds the calibrations of
    several policy kinds (``calibrate --update-profile``)."""
    path = Path(path)
    old: Dict[str, Dict[str, Any]] = {}
    kept: list = []
    if path.exists():
        old = read_guidance_profile(str(path))
        kept = [line[1:].strip() for line in path.read_text().splitlines() if line.startswith("#")]
    write_guidance_profile(path, {**old, **settings}, [*current_comments(kept, settings), *comments])


__all__ = ["read_guidance_profile", "write_guidance_profile", "update_guidance_profile", "toml_value"]
