"""The one rule that keeps published runs comparable: config fields added after runs
were published are left out of a manifest's config (and so of its hash) at their
defaults, so the runs made before them keep their hash, their ``--resume``, their merges
(``run/merge.py``) and their reuse (``run/reuse.py``)."""

from __future__ import annotations

import json
from typing import Any, Dict, Mapping, Tuple

from .. import _core
from ..envs.cameras import DEFAULT_IMAGE_SIZE
from ..vocabulary import DEFAULT_PRIMARY, DEFAULT_VARIANT

#: The core's guidance defaults, the only ones (the binding's signature equals them).
_G = _core.Guidance.defaults()
#: Config fields added after runs were published (a path of keys, its default): at that
#: default they are left out of the manifest's config, and so of the hash, so the runs
#: made before them keep their hash, their --resume and their merges (run/merge.py).
LATER_FIELDS: Tuple[Tuple[Tuple[str, ...], Any], ...] = (
    (("first_init_state",), 0),
    (("policy_guidance",), []),
    # The value runs had before the field: DDIM-10 (the default is DDPM-10 since; a run at
    # that default names it, so a manifest without dp_sampler still means DDIM-10).
    (("dp_sampler",), "ddim"),
    (("variant",), DEFAULT_VARIANT),
    (("primary",), list(DEFAULT_PRIMARY)),
    (("cameras",), []),
    (("image_size",), DEFAULT_IMAGE_SIZE),
    *((("guidance", k), _G[k]) for k in ("step_rule", "max_step", "max_halvings")),
)


def without_later_defaults(config: Mapping[str, Any]) -> Dict[str, Any]:
    """A copy of a JSON config with every :data:`LATER_FIELDS` entry at its default removed:
    the one rule that keeps published runs comparable.

    Example:
        >>> without_later_defaults({"dp_sampler": "ddim", "guidance": {"eta": 2.0, "step_rule": "raw"}, "variant": "shifted"})
        {'guidance': {'eta': 2.0}, 'variant': 'shifted'}
    """
    out = json.loads(json.dumps(config))
    for path, default in LATER_FIELDS:
        parent = out
        for key in path[:-1]:
            parent = parent.get(key, {}) if isinstance(parent, dict) else {}
        if isinstance(parent, dict) and path[-1] in parent and parent[path[-1]] == default:
            del parent[path[-1]]
    return out
