"""Values of the typed config from what the command line, the profiles and JSON give:
``build`` constructs a config dataclass with every value coerced to its field's type,
``coerce`` converts one value (strings parsed), ``_check_types`` checks a direct
construction. A value that does not convert is a ConfigError naming the field.

Example:
    >>> from typing import Optional, Tuple
    >>> coerce(Tuple[int, ...], "0,3", "tasks"), coerce(Optional[float], "none", "x"), coerce(bool, "true", "b")
    ((0, 3), None, True)
"""

from __future__ import annotations

import dataclasses
import json
from typing import Any, Mapping, Union, get_args, get_origin, get_type_hints

from ..errors import ConfigError


def build(cls: type, values: Mapping[str, Any], prefix: str) -> Any:
    """``cls(**values)`` with each value coerced to its field's type (strings from the
    command line parsed), unknown keys refused."""
    hints = get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls)]
    unknown = sorted(set(values) - set(names))
    if unknown:
        raise ConfigError(f"unknown {prefix.rstrip('.') or 'config'} keys {unknown}; valid: {', '.join(names)}")
    return cls(**{k: coerce(hints[k], v, prefix + k) for k, v in values.items()})


def coerce(tp: Any, value: Any, name: str) -> Any:
    """``value`` as type ``tp`` (int, float, str, bool, Optional, Union, Tuple), else a
    ConfigError naming the field. Strings are parsed (``"0.5"``, ``"true"``, ``"none"``,
    ``"0,3"`` or ``"[0, 3]"`` for tuples)."""
    origin, args = get_origin(tp), get_args(tp)
    if dataclasses.is_dataclass(tp):
        return value if isinstance(value, tp) else build(tp, value, name + ".")
    if origin is Union:
        if value is None or (isinstance(value, str) and value.lower() in ("none", "null")):
            if type(None) in args:
                return None
        errors = []
        for a in args:
            if a is type(None):
                continue
            try:
                return coerce(a, value, name)
            except ConfigError as e:
                errors.append(str(e))
        raise ConfigError(errors[-1] if errors else f"{name} must not be None")
    if origin is tuple:
        if isinstance(value, str):
            s = value.strip()
            value = json.loads(s) if s.startswith("[") else [v for v in s.replace(",", " ").split() if v]
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{name} must be a list, got {value!r}")
        elem = args[:1] * len(value) if len(args) == 2 and args[1] is Ellipsis else args
        if len(elem) != len(value):
            raise ConfigError(f"{name} must have {len(args)} values, got {list(value)!r}")
        return tuple(coerce(t, v, f"{name}[{i}]") for i, (t, v) in enumerate(zip(elem, value)))
    if tp is bool:
        if isinstance(value, str) and value.lower() in ("true", "false", "1", "0"):
            return value.lower() in ("true", "1")
        if isinstance(value, bool):
            return value
        raise ConfigError(f"{name} must be true or false, got {value!r}")
    if tp is int:
        if isinstance(value, str):
            try:
                return int(value)
            except ValueError:
                pass
        if isinstance(value, int) and not isinstance(value, bool):
            return value
        raise ConfigError(f"{name} must be an integer, got {value!r}")
    if tp is float:
        if isinstance(value, str):
            try:
                value = float(value)
            except ValueError:
                raise ConfigError(f"{name} must be a number, got {value!r}") from None
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            if value != value or value in (float("inf"), float("-inf")):
                raise ConfigError(f"{name} must be finite, got {value!r}")
            return float(value)
        raise ConfigError(f"{name} must be a number, got {value!r}")
    if tp is str:
        if isinstance(value, str):
            return value
        raise ConfigError(f"{name} must be a string, got {value!r}")
    raise ConfigError(f"{name}: unsupported field type {tp!r}")  # a programming error, named


def _check_types(obj: Any, prefix: str) -> None:
    """Direct constructions (not through :func:`build`) are type-checked too."""
    hints = get_type_hints(type(obj))
    for f in dataclasses.fields(obj):
        v = getattr(obj, f.name)
        c = coerce(hints[f.name], v, prefix + f.name)
        if c != v or type(c) is not type(v):
            object.__setattr__(obj, f.name, c)
