"""The object catalogue: every kind of object a suite may place, as robosuite objects.

Free objects (bowls, blocks, robosuite's mesh objects) get a free joint and are placed by
the init-state sampler; fixtures (cabinet, knob, button, slider, lamp) are articulated
MJCF bodies without a free joint, fixed at the position the suite gives them. Custom
objects are MJCF files under ``assets/`` loaded through robosuite's
:class:`~robosuite.models.objects.MujocoXMLObject`, so naming, merging and the
``bottom_site``/``top_site``/``horizontal_radius_site`` conventions are robosuite's own.

Example:
    >>> from prigo_harness.envs.objects import KINDS, build_object
    >>> obj = build_object("bowl_1", KINDS["bowl"], color=None, size=None)
    >>> obj.root_body
    'bowl_1_main'
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
from robosuite.models.objects import (
    BallObject,
    BottleObject,
    BoxObject,
    BreadObject,
    CanObject,
    CapsuleObject,
    CylinderObject,
    LemonObject,
    MilkObject,
    MujocoObject,
    MujocoXMLObject,
)

from ..errors import ConfigError

ASSETS = Path(__file__).with_name("assets")

COLORS: dict[str, tuple[float, float, float, float]] = {
    "red": (0.85, 0.1, 0.1, 1.0),
    "green": (0.1, 0.7, 0.2, 1.0),
    "blue": (0.1, 0.3, 0.85, 1.0),
    "yellow": (0.9, 0.8, 0.1, 1.0),
    "orange": (0.95, 0.5, 0.1, 1.0),
    "purple": (0.55, 0.2, 0.7, 1.0),
    "white": (0.9, 0.9, 0.9, 1.0),
}


@dataclass(frozen=True)
class Kind:
    """How to build one kind of object and how an expert grasps it.

    Attributes:
        make: builds the robosuite object from ``(name, rgba, size)``.
        free: whether the object has a free joint (else it is a fixture).
        joint: the articulated joint's name inside the MJCF (without prefix), if any.
        grasp: ``"centre"`` (rotationally symmetric), ``"box"`` (align the fingers with a
            face), ``"bar"`` (squeeze across the object's short x side), ``"rim"`` (grasp a
            bowl's wall), or ``""`` (not graspable).
        grasp_dz: height of the grasp point above the object's origin (m).
        height: the object's height (m), used for place heights.
        inner: half-extent (m) of the region inside a container or on a support.
    """

    make: Callable[[str, tuple[float, ...] | None, tuple[float, ...] | None], MujocoObject]
    free: bool = True
    joint: str = ""
    grasp: str = "centre"
    grasp_dz: float = 0.0
    height: float = 0.04
    inner: float = 0.0


class AssetObject(MujocoXMLObject):
    """A custom MJCF object from ``assets/<file>.xml``; fixtures get no free joint."""

    def __init__(self, name: str, file: str, free: bool) -> None:
        super().__init__(
            str(ASSETS / f"{file}.xml"),
            name=name,
            joints="default" if free else None,
            obj_type="all",
            duplicate_collision_geoms=True,
        )


def _asset(file: str, free: bool) -> Callable[..., MujocoObject]:
    return lambda name, rgba, size: AssetObject(name, file, free)


def _mesh(cls: type[MujocoXMLObject]) -> Callable[..., MujocoObject]:
    return lambda name, rgba, size: cls(name=name)


def _prim(cls: type, default_size: tuple[float, ...]) -> Callable[..., MujocoObject]:
    def make(name: str, rgba: tuple[float, ...] | None, size: tuple[float, ...] | None) -> MujocoObject:
        s = list(size or default_size)
        # Fixed sizes (size_min == size_max) keep the model identical across resets.
        return cls(name=name, size_min=s, size_max=s, rgba=list(rgba or COLORS["red"]), density=300.0)

    return make


KINDS: dict[str, Kind] = {
    "bowl": Kind(_asset("bowl", True), grasp="rim", grasp_dz=0.03, height=0.04, inner=0.04),
    "plate": Kind(_asset("plate", True), grasp="", height=0.008, inner=0.05),
    "basket": Kind(_asset("basket", True), grasp="", height=0.06, inner=0.06),
    "cabinet": Kind(_asset("cabinet", False), free=False, joint="slide", grasp="", height=0.14, inner=0.06),
    "knob": Kind(_asset("knob", False), free=False, joint="hinge", grasp="", height=0.06),
    "button": Kind(_asset("button", False), free=False, joint="press", grasp="", height=0.036),
    "slider": Kind(_asset("slider", False), free=False, joint="slide", grasp="", height=0.125),
    "lamp": Kind(_asset("lamp", False), free=False, grasp="", height=0.115),
    "can": Kind(_mesh(CanObject), grasp="centre", grasp_dz=0.0, height=0.1),
    "milk": Kind(_mesh(MilkObject), grasp="box", grasp_dz=0.0, height=0.16),
    "bread": Kind(_mesh(BreadObject), grasp="box", grasp_dz=0.0, height=0.075),
    "lemon": Kind(_mesh(LemonObject), grasp="centre", grasp_dz=0.0, height=0.055),
    # Grasped 3 cm above its centre: at the centre the fingers slip on the taper (38/50).
    "bottle": Kind(_mesh(BottleObject), grasp="centre", grasp_dz=0.03, height=0.157),
    "cube": Kind(_prim(BoxObject, (0.02, 0.02, 0.02)), grasp="box", height=0.04),
    "tower": Kind(_prim(BoxObject, (0.02, 0.02, 0.04)), grasp="box", grasp_dz=0.01, height=0.08),
    "bar": Kind(_prim(BoxObject, (0.018, 0.05, 0.018)), grasp="bar", height=0.036),
    "cylinder": Kind(_prim(CylinderObject, (0.02, 0.03)), grasp="centre", height=0.06),
    "ball": Kind(_prim(BallObject, (0.025,)), grasp="centre", height=0.05),
    "capsule": Kind(_prim(CapsuleObject, (0.016, 0.02)), grasp="centre", grasp_dz=0.0, height=0.072),
}


def kind(name: str) -> Kind:
    """The catalogue entry ``name``; a :class:`ConfigError` lists the valid kinds."""
    try:
        return KINDS[name]
    except KeyError:
        raise ConfigError(f"unknown object kind {name!r}; valid kinds: {sorted(KINDS)}") from None


def rgba_of(color: str | None) -> tuple[float, float, float, float] | None:
    """The RGBA of a named colour (None keeps the object's own colour)."""
    if color is None:
        return None
    if color not in COLORS:
        raise ConfigError(f"unknown colour {color!r}; valid colours: {sorted(COLORS)}")
    return COLORS[color]


def build_object(name: str, k: Kind, color: str | None, size: tuple[float, ...] | None) -> MujocoObject:
    """Builds the robosuite object ``name`` of kind ``k``."""
    return k.make(name, rgba_of(color), size)


def place_fixture(obj: MujocoObject, pos: np.ndarray, yaw: float) -> None:
    """Fixes a fixture's root body at world ``pos`` with heading ``yaw`` before the model is merged."""
    body = obj.get_obj()
    body.set("pos", " ".join(f"{v:.6f}" for v in pos))
    body.set("quat", f"{np.cos(yaw / 2):.6f} 0 0 {np.sin(yaw / 2):.6f}")
