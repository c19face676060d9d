"""Scene files: the validated, frozen description of what to simulate.

Data flows one way: YAML (or a dict of the same shape) → :func:`load_scene` →
a frozen :class:`Scene` → :class:`sandbox.system.ParticleSystem`. The schema is
declared once, with pydantic, so the checks, the defaults and the generated key
reference cannot drift apart. Numbers are strict (a quoted ``"0.01"`` is an
error, not a number) and must be finite; unknown keys are errors.

Units are SI throughout: m, kg, s, N.
"""

from __future__ import annotations

import difflib
import inspect
import math
import re
import types
import typing
from pathlib import Path
from typing import Annotated, Any, Literal, Union

from pydantic import (
    BaseModel,
    ConfigDict,
    Discriminator,
    Field,
    Strict,
    Tag,
    ValidationError,
    field_validator,
    model_validator,
)

from .limits import LIMITS, Limits, f32_issues, memory_issues
from .yamlio import YamlDocument, YamlError, load_yaml

__all__ = [
    "Scene", "SceneError", "SceneIssue", "load_scene",
    "ParticlesBody", "ClothBody", "ParticleSpec", "SpringSpec", "SpringFamily", "ClothSprings",
    "IntegratorSpec", "CameraSpec", "WindSpec",
    "OrbitMotion", "OscillateMotion", "KeyframeMotion", "Keyframe", "PinGroup",
    "SphereObstacle", "PlaneObstacle", "BoxObstacle", "CapsuleObstacle", "ConstraintSpec", "RelaxationSpec",
]

Float = Annotated[float, Strict()]
PositiveFloat = Annotated[float, Strict(), Field(gt=0)]
NonNegativeFloat = Annotated[float, Strict(), Field(ge=0)]
Int = Annotated[int, Strict()]
Bool = Annotated[bool, Strict()]
Vec3 = tuple[Float, Float, Float]
SpringModel = Literal["hooke", "strain"]


class _Spec(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class IntegratorSpec(_Spec):
    """An integrator chosen by name, with keyword parameters for its constructor."""

    model_config = ConfigDict(extra="allow", frozen=True, allow_inf_nan=False)
    name: str = Field(description="registered id, 'package.module:Class', or a file './file.py' or "
                                  "'./file.py:Class' (relative to the scene file)")

    @property
    def params(self) -> dict[str, Any]:
        return dict(self.model_extra or {})


INTEGRATOR_TAGS = ("integrator id", "integrator mapping")


def _integrator_form(value) -> str | None:
    if isinstance(value, str):
        return INTEGRATOR_TAGS[0]
    return INTEGRATOR_TAGS[1] if isinstance(value, (dict, IntegratorSpec)) else None


IntegratorChoice = Annotated[
    Union[Annotated[str, Tag(INTEGRATOR_TAGS[0])], Annotated[IntegratorSpec, Tag(INTEGRATOR_TAGS[1])]],
    Discriminator(_integrator_form, custom_error_type="integrator_form",
                  custom_error_message="expected an integrator id such as 'rk4' or a mapping with 'name'")]


def _nonzero(value, what: str):
    if sum(c * c for c in value) == 0.0:
        raise ValueError(f"{what} must not be the zero vector")
    return value


# --------------------------------------------------------------------------- kinematic motion


class OrbitMotion(_Spec):
    """Rotation about an axis at a constant angular speed (a carousel); see :mod:`sandbox.motion`."""

    type: Literal["orbit"]
    center: Vec3 = Field((0.0, 0.0, 0.0), description="a point on the rotation axis [m]")
    axis: Vec3 = Field((0.0, 1.0, 0.0), description="rotation axis, right-handed (normalised)")
    period: PositiveFloat = Field(description="time for one revolution [s]")
    turn: Bool = Field(True, description="true: the object turns with the orbit (a carousel seat); "
                                         "false: it keeps its orientation (a Ferris wheel gondola)")
    spin_up: NonNegativeFloat = Field(0.0, description="time to reach full angular speed from rest [s]")

    @field_validator("axis")
    @classmethod
    def _axis_not_zero(cls, value):
        return _nonzero(value, "the orbit axis")


class OscillateMotion(_Spec):
    """A straight back-and-forth: ``d(t) = amplitude (1 - cos(2 pi t / period)) / 2``."""

    type: Literal["oscillate"]
    amplitude: Vec3 = Field(description="the farthest displacement from the start [m]; "
                                        "its direction is the line of motion")
    period: PositiveFloat = Field(description="time for one there-and-back [s]")


class Keyframe(_Spec):
    time: NonNegativeFloat = Field(description="time of this key [s]")
    offset: Vec3 = Field((0.0, 0.0, 0.0), description="displacement from the initial position [m]")
    angle: Float = Field(0.0, description="rotation about the motion's axis through its pivot [deg]")


class KeyframeMotion(_Spec):
    """Keys of offset and turning angle, linearly interpolated; held before the first and after the last."""

    type: Literal["keyframes"]
    keys: list[Keyframe] = Field(min_length=1, description="keys in increasing time")
    axis: Vec3 = Field((0.0, 1.0, 0.0), description="axis of the keys' rotation (normalised)")
    pivot: Vec3 | None = Field(None, description="rotation centre at t = 0 [m]; "
                                                 "default: the object's centre (pin group centroid)")
    loop: Bool = Field(False, description="repeat from the first key after the last")

    @field_validator("axis")
    @classmethod
    def _axis_not_zero(cls, value):
        return _nonzero(value, "the keyframe axis")

    @field_validator("keys")
    @classmethod
    def _increasing(cls, keys):
        if any(b.time <= a.time for a, b in zip(keys, keys[1:])):
            raise ValueError("key times must increase strictly")
        return keys


Motion = Annotated[Union[OrbitMotion, OscillateMotion, KeyframeMotion], Field(discriminator="type")]


class ParticleSpec(_Spec):
    position: Vec3 = Field(description="initial position [m]")
    velocity: Vec3 = Field((0.0, 0.0, 0.0), description="initial velocity [m/s]")
    mass: PositiveFloat = Field(1.0, description="mass [kg]")
    pinned: Bool = Field(False, description="a pinned particle never moves")
    motion: Motion | None = Field(None, description="kinematic path of a pinned particle")


class SpringSpec(_Spec):
    i: Annotated[int, Strict(), Field(ge=0)] = Field(description="index of the first end in this body")
    j: Annotated[int, Strict(), Field(ge=0)] = Field(description="index of the second end in this body")
    ks: PositiveFloat = Field(description="stiffness [N/m] (hooke) or [N] (strain)")
    kd: NonNegativeFloat = Field(0.0, description="damping coefficient [N s/m]")
    rest_length: PositiveFloat | None = Field(None, description="rest length [m]; default: initial distance")
    model: SpringModel = Field("hooke", description="hooke: ks (|d| - l0); strain: ks (|d| - l0) / l0")


class ParticlesBody(_Spec):
    """Free-form particles joined by explicitly listed springs."""

    type: Literal["particles"]
    name: str | None = Field(None, description="shown in the viewer")
    particles: list[ParticleSpec] = Field(min_length=1, description="the particles, numbered from 0 in this order")
    springs: list[SpringSpec] = Field(default_factory=list, description="springs between this body's particles")


class SpringFamily(_Spec):
    ks: PositiveFloat = Field(description="stiffness [N/m] (hooke) or [N] (strain)")
    kd: NonNegativeFloat = Field(0.0, description="damping coefficient [N s/m]")
    model: SpringModel = Field("hooke", description="hooke: ks (|d| - l0); strain: ks (|d| - l0) / l0")


class ClothSprings(_Spec):
    """The cloth's three spring families; each key replaces that family's defaults as a whole."""

    structural: SpringFamily = Field(SpringFamily(ks=2000.0, kd=0.5),
                                     description="between neighbours along rows and columns (stretch)")
    shear: SpringFamily = Field(SpringFamily(ks=500.0, kd=0.2), description="along both diagonals of each cell")
    bending: SpringFamily = Field(SpringFamily(ks=100.0, kd=0.05),
                                  description="between every second particle along rows and columns")


PIN_NAMES = ("top_left", "top_right", "bottom_left", "bottom_right",
             "top_edge", "bottom_edge", "left_edge", "right_edge")
PinName = Literal[PIN_NAMES]
PinIndex = Annotated[int, Strict(), Field(ge=0)]

# A pin has several forms; a callable discriminator picks the one the data has, so a mistake gets one
# message for that form (or one message listing the forms) instead of one per union member.
PIN_TAGS = ("pin name", "pin index", "pin group", "pin list")
PIN_FORMS = "a corner/edge name, an index or a mapping with 'at'"
PIN_ITEM_FORMS = "a corner/edge name or an index"


def _pin_form(value) -> str | None:
    if isinstance(value, str):
        return PIN_TAGS[0]
    if isinstance(value, int):
        return PIN_TAGS[1]
    return PIN_TAGS[2] if isinstance(value, (dict, PinGroup)) else None  # PinGroup: defined below


def _pin_item_form(value) -> str | None:
    form = _pin_form(value)
    return form if form in PIN_TAGS[:2] else None


def _pin_at_form(value) -> str | None:
    return PIN_TAGS[3] if isinstance(value, (list, tuple)) else _pin_item_form(value)


PinItem = Annotated[Union[Annotated[PinName, Tag(PIN_TAGS[0])], Annotated[PinIndex, Tag(PIN_TAGS[1])]],
                    Discriminator(_pin_item_form, custom_error_type="pin_form",
                                  custom_error_message=f"expected {PIN_ITEM_FORMS}")]


class PinGroup(_Spec):
    """Pins that move together along a kinematic ``motion`` (a cape's top edge on a moving anchor)."""

    at: Annotated[Union[Annotated[PinName, Tag(PIN_TAGS[0])], Annotated[PinIndex, Tag(PIN_TAGS[1])],
                        Annotated[list[PinItem], Tag(PIN_TAGS[3])]],
                  Discriminator(_pin_at_form, custom_error_type="pin_form",
                                custom_error_message=f"expected {PIN_ITEM_FORMS}, or a list of them")] = Field(
        description="a corner or edge name, a particle index, or a list of them")
    motion: Motion | None = Field(None, description="path of the pinned particles; none: they stay put")

    @property
    def items(self) -> list:
        return list(self.at) if isinstance(self.at, list) else [self.at]


Pin = Annotated[Union[Annotated[PinName, Tag(PIN_TAGS[0])], Annotated[PinIndex, Tag(PIN_TAGS[1])],
                      Annotated[PinGroup, Tag(PIN_TAGS[2])]],
                Discriminator(_pin_form, custom_error_type="pin_form", custom_error_message=f"expected {PIN_FORMS}")]


class ClothBody(_Spec):
    """A rectangular grid of particles with structural, shear and bending springs.

    Particles are numbered row-major from the top-left corner: index 0 is
    top-left, ``nx - 1`` top-right, ``nx * (ny - 1)`` bottom-left.
    """

    type: Literal["cloth"]
    name: str | None = Field(None, description="shown in the viewer")
    size: tuple[PositiveFloat, PositiveFloat] = Field((1.0, 1.0), description="width and height [m]")
    resolution: tuple[Annotated[int, Strict(), Field(ge=2)], Annotated[int, Strict(), Field(ge=2)]] = Field(
        (32, 32), description="particles along the width and the height (nx, ny); at least 2 x 2")
    mass: PositiveFloat = Field(1.0, description="total mass [kg]")
    position: Vec3 = Field((0.0, 0.0, 0.0), description="centre [m]")
    orientation: Literal["vertical", "horizontal"] = Field(
        "vertical", description="vertical: in the x-y plane; horizontal: in the x-z plane")
    springs: ClothSprings = Field(ClothSprings(), description="stiffness and damping of the spring families")
    pins: list[Pin] = Field(
        default_factory=list, description="pinned particles: a corner or edge name, a particle index, or a "
                                          "mapping {at: ..., motion: ...} for pins that follow a motion")

    @property
    def count(self) -> int:
        return self.resolution[0] * self.resolution[1]


Body = Annotated[Union[ParticlesBody, ClothBody], Field(discriminator="type")]


# --------------------------------------------------------------------------- obstacles and constraints


class _ObstacleSpec(_Spec):
    """Collision parameters shared by every obstacle (see :mod:`constraints.collision`)."""

    name: str | None = Field(None, description="shown in the viewer")
    stiffness: NonNegativeFloat = Field(
        1e4, description="repulsion per metre of penetration [1/s^2]: f = m stiffness depth n, "
                         "mass-proportional so one value suits any cloth resolution; 0: no force")
    damping: NonNegativeFloat = Field(0.0, description="repulsion damping of the approach speed [1/s]")
    friction: NonNegativeFloat = Field(0.5, description="Coulomb friction coefficient of the projection")
    margin: NonNegativeFloat = Field(0.005, description="skin kept between particles and the surface [m]")
    projection: Bool = Field(True, description="push penetrating particles back to the surface each step")
    motion: Motion | None = Field(None, description="kinematic motion of the obstacle")


class SphereObstacle(_ObstacleSpec):
    type: Literal["sphere"]
    center: Vec3 = Field((0.0, 0.0, 0.0), description="centre [m]")
    radius: PositiveFloat = Field(description="radius [m]")


class PlaneObstacle(_ObstacleSpec):
    """An infinite plane; the side the normal points to is outside."""

    type: Literal["plane"]
    point: Vec3 = Field((0.0, 0.0, 0.0), description="a point on the plane [m]")
    normal: Vec3 = Field((0.0, 1.0, 0.0), description="outward normal (normalised)")

    @field_validator("normal")
    @classmethod
    def _normal_not_zero(cls, value):
        return _nonzero(value, "the plane normal")


class BoxObstacle(_ObstacleSpec):
    """A box, axis-aligned at t = 0 (a turning motion turns it)."""

    type: Literal["box"]
    center: Vec3 = Field((0.0, 0.0, 0.0), description="centre [m]")
    size: tuple[PositiveFloat, PositiveFloat, PositiveFloat] = Field(description="edge lengths along x, y, z [m]")


class CapsuleObstacle(_ObstacleSpec):
    """All points within ``radius`` of the segment from ``a`` to ``b``."""

    type: Literal["capsule"]
    a: Vec3 = Field(description="first end of the axis segment [m]")
    b: Vec3 = Field(description="second end of the axis segment [m]")
    radius: PositiveFloat = Field(description="radius [m]")

    @model_validator(mode="after")
    def _ends_distinct(self):
        if self.a == self.b:
            raise ValueError("a capsule needs two distinct ends 'a' and 'b' (use a sphere otherwise)")
        return self


Obstacle = Annotated[Union[SphereObstacle, PlaneObstacle, BoxObstacle, CapsuleObstacle],
                     Field(discriminator="type")]


class ConstraintSpec(_Spec):
    """A constraint plugin chosen by ``type``; its other keys are the plugin's parameters."""

    model_config = ConfigDict(extra="allow", frozen=True, allow_inf_nan=False)
    type: str = Field(description="constraint id ('distance'), 'package.module:Class', './file.py:Class', "
                                  "or 'relaxation' for the solver settings")

    @property
    def params(self) -> dict[str, Any]:
        return dict(self.model_extra or {})


class RelaxationSpec(_Spec):
    """How the position constraints are solved each step (iterated relaxation)."""

    type: Literal["relaxation"]
    iterations: Annotated[int, Strict(), Field(ge=1, le=10_000)] = Field(
        10, description="passes over all position constraints per step")
    tolerance: NonNegativeFloat = Field(
        0.0, description="stop early once the largest violation is below this [m]; 0: always run every "
                         "iteration (no read-back from the device per iteration)")
    method: Literal["gauss_seidel", "jacobi"] = Field(
        "gauss_seidel", description="gauss_seidel: corrections applied at once, springs in colour order; "
                                    "jacobi: corrections averaged per particle, applied after each pass")
    omega: Annotated[float, Strict(), Field(gt=0, lt=2)] = Field(
        1.5, description="over-relaxation of the averaged Jacobi corrections")


class CameraSpec(_Spec):
    """Where the viewer and the video camera start; default: framed from the scene's bounds."""

    position: Vec3 | None = Field(None, description="eye position [m]; default: in front of the scene")
    target: Vec3 | None = Field(None, description="the point looked at [m]; default: the scene's centre")
    fov: Annotated[float, Strict(), Field(gt=0, lt=180)] = Field(45.0, description="vertical field of view [deg]")


class WindSpec(_Spec):
    """Moving air: each free particle is dragged towards the air velocity.

    ``a = coupling (u - v)`` with the air velocity ``u = speed * direction``,
    modulated by gusts that travel with the air (see :mod:`sandbox.wind`).
    """

    direction: Vec3 = Field((1.0, 0.0, 0.0), description="direction the air moves to (normalised)")
    speed: NonNegativeFloat = Field(2.0, description="air speed [m/s]")
    coupling: PositiveFloat = Field(1.0, description="drag rate towards the air velocity [1/s]")
    gust: NonNegativeFloat = Field(0.0, description="relative gust amplitude; 0 = steady, 1 = 0 to 2x speed")
    gust_frequency: PositiveFloat = Field(0.5, description="gusts per second [Hz]")
    enabled: Bool = Field(True, description="the viewer can switch the wind on and off")

    @field_validator("direction")
    @classmethod
    def _direction_not_zero(cls, value):
        if sum(c * c for c in value) == 0.0:
            raise ValueError("the wind direction must not be the zero vector")
        return value


class Scene(_Spec):
    """A complete scene: global settings and the bodies to simulate."""

    name: str | None = Field(None, description="shown in captions and window titles")
    dt: PositiveFloat = Field(description="time step [s]")
    gravity: Vec3 = Field((0.0, -9.81, 0.0), description="gravitational acceleration [m/s^2]")
    drag: NonNegativeFloat = Field(0.0, description="linear air drag, f = -drag v [N s/m]")
    integrator: IntegratorChoice = Field(
        "symplectic_euler", description="integrator id ('rk4'), 'package.module:Class', './file.py' or "
                                        "'./file.py:Class' (relative to the scene file), or a mapping "
                                        "{name: ..., parameter: value} (see 'cloth-sandbox plugins')")
    bodies: list[Body] = Field(min_length=1, description="what to simulate: cloths and free particles")
    camera: CameraSpec | None = Field(None, description="initial viewer and video camera")
    wind: WindSpec | None = Field(None, description="moving air acting on every free particle")
    obstacles: list[Obstacle] = Field(default_factory=list, description="spheres, planes, boxes and capsules "
                                      "the particles collide with")
    constraints: list[ConstraintSpec] = Field(
        default_factory=list, description="position constraints, applied in this order after each step "
                                          "(obstacle collisions last), and at most one 'relaxation' entry")

    @field_validator("integrator", mode="before")
    @classmethod
    def _integrator_name_is_text(cls, value):
        if isinstance(value, dict) and "name" not in value:
            raise ValueError("an integrator mapping needs a 'name'")
        return value

    @property
    def integrator_name(self) -> str:
        return self.integrator if isinstance(self.integrator, str) else self.integrator.name

    @property
    def integrator_params(self) -> dict[str, Any]:
        return {} if isinstance(self.integrator, str) else self.integrator.params

    @property
    def relaxation(self) -> RelaxationSpec:
        """The solver settings: the scene's ``relaxation`` entry or the defaults."""
        for spec in self.constraints:
            if spec.type == "relaxation":
                return RelaxationSpec.model_validate({"type": "relaxation", **spec.params})
        return RelaxationSpec(type="relaxation")


# --------------------------------------------------------------------------- errors


class SceneIssue(typing.NamedTuple):
    """One problem in a scene: where it is and what is wrong."""

    path: str
    message: str
    file: str | None = None
    line: int | None = None
    column: int | None = None

    def __str__(self) -> str:
        where = ":".join(str(p) for p in (self.file, self.line, self.column) if p is not None)
        where = f"{where}: " if where else ""
        key = f"{self.path}: " if self.path else ""
        return f"{where}{key}{self.message}"


class SceneError(ValueError):
    """A scene that cannot be used; ``issues`` lists every problem found."""

    def __init__(self, issues: list[SceneIssue] | str):
        if isinstance(issues, str):
            issues = [SceneIssue("", issues)]
        self.issues = list(issues)
        super().__init__("\n".join(str(i) for i in self.issues))


def format_path(path) -> str:
    """``("bodies", 0, "springs", 3, "ks")`` → ``"bodies[0].springs[3].ks"``."""
    out = ""
    for part in path:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out


def _data_path(data, loc) -> tuple:
    """Drop pydantic's union-tag entries from ``loc`` so it matches the data."""
    path, node, tagged = [], data, set()
    for part in loc:
        if isinstance(node, dict) and part == node.get("type") and id(node) not in tagged:
            tagged.add(id(node))  # the discriminated union's tag comes first
            continue
        if part in PIN_TAGS + INTEGRATOR_TAGS and not (isinstance(node, dict) and part in node):
            continue  # the tag of a callable-discriminated union (a pin's or an integrator's form)
        if isinstance(node, list) and isinstance(part, int) and part < len(node):
            node = node[part]
        elif isinstance(node, dict) and part in node:
            node = node[part]
        else:
            node = None
        path.append(part)
    return tuple(path)


def _strip_annotated(node_type):
    while typing.get_origin(node_type) is Annotated:
        node_type = typing.get_args(node_type)[0]
    return node_type


def _unwrap(node_type, data):
    """Strip ``Annotated`` and ``None`` from ``node_type`` and pick the union member ``data`` selects."""
    node_type = _strip_annotated(node_type)
    while typing.get_origin(node_type) in (Union, types.UnionType):
        members = [_strip_annotated(m) for m in typing.get_args(node_type) if m is not type(None)]
        models = [m for m in members if isinstance(m, type) and issubclass(m, BaseModel)]
        typed = [m for m in models if isinstance(data, dict) and "type" in m.model_fields
                 and typing.get_args(m.model_fields["type"].annotation) == (data.get("type"),)]
        lists = [m for m in members if typing.get_origin(m) in (list, tuple)]
        if len(members) == 1:
            node_type = members[0]
        elif typed or (isinstance(data, dict) and len(models) == 1):
            node_type = (typed or models)[0]
        elif isinstance(data, list) and len(lists) == 1:
            node_type = lists[0]
        else:
            return None
    return node_type


def _annotation_at(path, data):
    """The schema type of the value at ``path`` in ``data`` (``None`` where it cannot be told)."""
    node_type: Any = Scene
    for part in path:
        node_type = _unwrap(node_type, data)
        origin, args = typing.get_origin(node_type), typing.get_args(node_type)
        if isinstance(part, int) and origin is list:
            node_type = args[0]
        elif isinstance(part, int) and origin is tuple and part < len(args):
            node_type = args[part]
        elif isinstance(part, str) and isinstance(node_type, type) and issubclass(node_type, BaseModel):
            info = node_type.model_fields.get(part)
            if info is None:
                return None
            node_type = info.annotation
        else:
            return None
        data = data[part] if isinstance(data, (dict, list)) and _has(data, part) else None
    return _unwrap(node_type, data)


def _model_at(path, data) -> type[BaseModel] | None:
    """The schema model that holds the mapping at ``path`` (for did-you-mean)."""
    node_type = _annotation_at(path, data)
    return node_type if isinstance(node_type, type) and issubclass(node_type, BaseModel) else None


def _has(container, key) -> bool:
    if isinstance(container, dict):
        return key in container
    return isinstance(key, int) and 0 <= key < len(container)


def _yaml_text(value, limit: int = 60) -> str:
    """``value`` written as in a YAML file (``true``, ``null``, ``[1, 0]``), shortened to ``limit``."""
    def text(v, depth=0) -> str:
        if depth > limit // 2:  # a deeper value would not show in the shortened text anyway
            return "..."
        if v is None:
            return "null"
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, float) and not math.isfinite(v):
            return ".nan" if math.isnan(v) else (".inf" if v > 0 else "-.inf")
        if isinstance(v, (list, tuple)):
            return "[" + ", ".join(text(x, depth + 1) for x in v[:limit]) + ("..." if len(v) > limit else "") + "]"
        if isinstance(v, dict):
            items = list(v.items())
            return ("{" + ", ".join(f"{k}: {text(x, depth + 1)}" for k, x in items[:limit])
                    + ("..." if len(items) > limit else "") + "}")
        return repr(v)
    out = text(value)
    return out if len(out) <= limit else out[:limit - 3] + "..."


def _unknown_key(key, known) -> str:
    close = difflib.get_close_matches(str(key), known, n=1)
    message = f"unknown key '{key}'" + (f"; did you mean '{close[0]}'?" if close else "")
    return message + (f" (allowed: {', '.join(known)})" if known else "")


def _did_you_mean(found, choices: str) -> str:
    """``"; did you mean 'cloth'?"`` for a ``found`` text close to one of the quoted ``choices``."""
    close = difflib.get_close_matches(str(found), re.findall(r"'([^']*)'", choices), n=1)
    return f"; did you mean '{close[0]}'?" if close and isinstance(found, str) else ""


def _expected(error: dict) -> str:
    kind, ctx = error["type"], error.get("ctx", {})
    messages = {
        "float_type": "expected a number",
        "int_type": "expected a whole number",
        "bool_type": "expected true or false",
        "string_type": "expected text",
        "finite_number": "expected a finite number (no .nan or .inf)",
        "missing": "required key is missing",
        "greater_than": f"expected a number > {ctx.get('gt')}",
        "greater_than_equal": f"expected a number >= {ctx.get('ge')}",
        "less_than": f"expected a number < {ctx.get('lt')}",
        "less_than_equal": f"expected a number <= {ctx.get('le')}",
        "too_short": f"expected at least {ctx.get('min_length')} item(s)",
        "too_long": f"expected at most {ctx.get('max_length')} item(s)",
        "tuple_type": "expected a list",
        "list_type": "expected a list",
        "dict_type": "expected a mapping",
        "model_type": "expected a mapping",
        "model_attributes_type": "expected a mapping",
        "literal_error": f"expected one of {ctx.get('expected')}",
        "union_tag_invalid": f"unknown type '{ctx.get('tag')}'; expected one of {ctx.get('expected_tags')}",
        "union_tag_not_found": "missing 'type'; expected one of 'particles', 'cloth'",
        "value_error": str(ctx.get("error", "")),
    }
    return messages.get(kind, error["msg"])


def _error_message(error: dict, known=None) -> str:
    """What was found and what was expected, for one pydantic error (``known``: the keys allowed there)."""
    kind, ctx = error["type"], error.get("ctx", {})
    if kind == "extra_forbidden":
        return _unknown_key(error["loc"][-1], known or [])
    message = _expected(error)
    if kind == "union_tag_invalid":
        return message + _did_you_mean(ctx.get("tag"), ctx.get("expected_tags", ""))
    if "input" in error and kind not in ("missing", "union_tag_not_found"):
        if not (kind == "value_error" and isinstance(error["input"], dict)):  # the mapping itself
            message += f", found {_yaml_text(error['input'])}"
    if kind == "literal_error":
        message += _did_you_mean(error.get("input"), ctx.get("expected", ""))
    return message


def _describe(error: dict, data, doc: YamlDocument | None) -> SceneIssue:
    path = _data_path(data, error["loc"])
    kind, found = error["type"], error.get("input")
    known = None
    if kind == "union_tag_not_found":
        names = [p for p in path if isinstance(p, str)]
        tags = {"obstacles": "'sphere', 'plane', 'box', 'capsule'", "motion": "'orbit', 'oscillate', 'keyframes'"}
        message = f"missing 'type'; expected one of {tags.get(names[-1] if names else '', repr('particles') + ', ' + repr('cloth'))}"
    else:
        if kind == "extra_forbidden":
            model = _model_at(path[:-1], data)
            known = sorted(model.model_fields) if model else []
        message = _error_message(error, known)
    # a vector of the wrong length: one message at the vector, not one per missing coordinate
    is_short = kind == "missing" and path and isinstance(path[-1], int)
    if is_short or kind in ("too_long", "tuple_type") and error.get("ctx", {}).get("field_type", "Tuple") == "Tuple":
        vector_path = path[:-1] if is_short else path
        vector = _annotation_at(vector_path, data)
        if typing.get_origin(vector) is tuple and Ellipsis not in typing.get_args(vector):
            path, size = vector_path, len(typing.get_args(vector))
            found = _value_at(data, path)
            count = f"{len(found)}: " if isinstance(found, (list, tuple)) else ""
            message = f"expected a list of {size} numbers, found {count}{_yaml_text(found)}"
    pos = doc.position(path) if doc else None
    return SceneIssue(format_path(path), message, doc.file if doc else None, *(pos or (None, None)))


def _value_at(data, path):
    for part in path:
        if not (isinstance(data, (dict, list)) and _has(data, part)):
            return None
        data = data[part]
    return data


def _semantic_issues(scene: Scene) -> list[tuple[tuple, str]]:
    """Checks that need more than one key or a registry: indices in range, distinct ends, pins, plugins."""
    return _checks(list(enumerate(scene.bodies)), scene.integrator, list(enumerate(scene.constraints)),
                   list(scene.bodies))


def _partial_semantic_issues(data: dict, errors: list[dict]) -> list[tuple[tuple, str]]:
    """The checks of :func:`_semantic_issues` on each body, the integrator and each constraint that
    passed pydantic, so a file's errors all come at once."""
    from pydantic import TypeAdapter

    locs = [tuple(e["loc"]) for e in errors]

    def valid_items(key, adapter):
        raw = data.get(key, [])
        if not isinstance(raw, list) or (key,) in locs:
            return []
        out = []
        for k, item in enumerate(raw):
            if not any(loc[:2] == (key, k) for loc in locs):
                try:
                    out.append((k, adapter.validate_python(item)))
                except ValidationError:
                    pass
        return out

    integrator = None
    if not any(loc[:1] == ("integrator",) for loc in locs):
        integrator = TypeAdapter(IntegratorChoice).validate_python(data.get("integrator", "symplectic_euler"))
    bodies = valid_items("bodies", TypeAdapter(Body))
    raw_bodies = data.get("bodies")
    complete = isinstance(raw_bodies, list) and len(bodies) == len(raw_bodies)
    return _checks(bodies, integrator, valid_items("constraints", TypeAdapter(ConstraintSpec)),
                   [body for _, body in bodies] if complete else None)


def _checks(bodies: list[tuple[int, Any]], integrator, constraints: list[tuple[int, ConstraintSpec]],
            all_bodies: list | None):
    issues = [issue for b, body in bodies for issue in _body_issues(b, body)]
    if integrator is not None:
        issues += _integrator_issues(integrator)
    return issues + _constraint_issues(constraints, all_bodies)


def _integrator_issues(spec: str | IntegratorSpec) -> list[tuple[tuple, str]]:
    """Resolve the integrator through the registry and check its parameters against its constructor."""
    from .registry import INTEGRATORS  # (the registry imports the plugin base classes, and Taichi)
    from .plugins import PluginError

    name, params = (spec, {}) if isinstance(spec, str) else (spec.name, spec.params)
    try:
        cls = INTEGRATORS.get(name)
    except PluginError as exc:
        return [(("integrator",) if isinstance(spec, str) else ("integrator", "name"), str(exc))]
    try:
        parameters = inspect.signature(cls).parameters.values()
    except (TypeError, ValueError):
        return []
    if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in parameters):
        return []
    accepted = [p.name for p in parameters if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)]
    takes = f"its parameters: {', '.join(accepted)}" if accepted else "it takes none"
    issues = []
    for key in params:
        if key not in accepted:
            close = difflib.get_close_matches(key, accepted, n=1)
            hint = f"; did you mean '{close[0]}'?" if close else ""
            issues.append((("integrator", key), f"integrator '{name}' has no parameter '{key}'{hint} ({takes})"))
    return issues


def _body_issues(b: int, body) -> list[tuple[tuple, str]]:
    issues = []
    if isinstance(body, ParticlesBody):
        n = len(body.particles)
        for s, spring in enumerate(body.springs):
            for end in ("i", "j"):
                if getattr(spring, end) >= n:
                    issues.append((("bodies", b, "springs", s, end),
                                   f"particle index {getattr(spring, end)} out of range (body has {n})"))
            if spring.i == spring.j:
                issues.append((("bodies", b, "springs", s, "j"), "a spring needs two distinct particles"))
            elif spring.rest_length is None and max(spring.i, spring.j) < n:
                pi, pj = body.particles[spring.i].position, body.particles[spring.j].position
                if math.dist(pi, pj) == 0.0:  # scaled, so 1e300 apart does not overflow
                    issues.append((("bodies", b, "springs", s),
                                   "the ends start at the same position: give a rest_length"))
        for k, particle in enumerate(body.particles):
            if particle.motion is not None and not particle.pinned:
                issues.append((("bodies", b, "particles", k, "motion"),
                               "a motion moves pinned particles only: add 'pinned: true'"))
    else:
        for p, pin in enumerate(body.pins):
            if isinstance(pin, int) and pin >= body.count:
                issues.append((("bodies", b, "pins", p),
                               f"particle index {pin} out of range (cloth has {body.count})"))
            if isinstance(pin, PinGroup):
                for q, item in enumerate(pin.items):
                    if isinstance(item, int) and item >= body.count:
                        where = ("bodies", b, "pins", p, "at") + ((q,) if isinstance(pin.at, list) else ())
                        issues.append((where, f"particle index {item} out of range (cloth has {body.count})"))
    return issues


def _constraint_issues(constraints: list[tuple[int, ConstraintSpec]], bodies: list | None) -> list[tuple[tuple, str]]:
    """Resolve each constraint plugin, check its parameters against its ``params_model`` and, when
    every body is valid (``bodies``), against the scene with the plugin's ``check_scene``."""
    from .registry import CONSTRAINTS  # (the registry imports the plugin base classes, and Taichi)
    from .plugins import PluginError

    issues = []
    relaxations = [k for k, spec in constraints if spec.type == "relaxation"]
    issues += [(("constraints", k, "type"), "only one 'relaxation' entry is allowed") for k in relaxations[1:]]
    for k, spec in constraints:
        if spec.type == "collision":
            issues.append((("constraints", k, "type"), "obstacle collision is added automatically for the "
                           "scene's 'obstacles' (set stiffness, friction and margin there); remove this entry"))
            continue
        cls = None
        if spec.type == "relaxation":
            model, params = RelaxationSpec, {"type": "relaxation", **spec.params}
        else:
            try:
                cls = CONSTRAINTS.get(spec.type)
            except PluginError as exc:
                issues.append((("constraints", k, "type"), str(exc)))
                continue
            model, params = getattr(cls, "params_model", None), spec.params
        if model is not None:
            try:
                model.model_validate(params)
            except ValidationError as exc:
                for error in exc.errors():
                    known = ["type", *sorted(name for name in model.model_fields if name != "type")]
                    message = _error_message(error, known)
                    issues.append((("constraints", k, *error["loc"]), message))
                continue
        if cls is not None and bodies is not None:
            issues += [(("constraints", k, *loc), message) for loc, message in cls.check_scene(params, bodies)]
    return issues


def load_scene(source: Scene | dict | str | Path, overrides=(), *, precision: str | None = None,
               limits: Limits | None = None) -> Scene:
    """Load and validate a scene.

    Args:
        source: a YAML file path, a dict of the same structure, or a ``Scene``.
        overrides: ``"key.path=value"`` texts applied before validation
            (see :mod:`sandbox.overrides`); not with a ``Scene``.
        precision: ``"f32"`` also checks that every value fits a 32-bit float; the memory the
            scene needs is estimated for this precision (f32 when not given).
        limits: file size, nesting, alias and memory bounds (default :data:`sandbox.limits.LIMITS`).

    Returns:
        The frozen, validated scene.

    Raises:
        SceneError: listing every problem, each with its key path (and file,
            line and column when read from a file).
    """
    limits = limits or LIMITS
    if isinstance(source, Scene) and not overrides:
        if precision is None:
            return source
        problems = _limit_issues(source, source.model_dump(), precision, limits)
        if problems:
            raise SceneError([SceneIssue(format_path(p), m) for p, m in problems])
        return source
    if isinstance(source, Scene):
        source = source.model_dump(exclude_unset=True)
    doc = None
    if isinstance(source, (str, Path)):
        try:
            doc = load_yaml(source, limits=limits)
        except YamlError as exc:
            raise SceneError([SceneIssue(format_path(exc.path), exc.message, exc.file, exc.line,
                                         exc.column)]) from None
        except OSError as exc:
            raise SceneError([SceneIssue("", f"cannot read scene file: {exc.strerror}", str(source))]) from None
        data = doc.data
    else:
        data = _plain(source, limits.nesting)
    if not isinstance(data, dict):
        pos = doc.position(()) if doc else (None, None)
        found = {list: "a list", str: "text", int: "a number", float: "a number", bool: "true or false"}
        raise SceneError([SceneIssue("", "a scene must be a mapping of keys such as 'dt:' and 'bodies:', found "
                                         f"{found.get(type(data), type(data).__name__)}",
                                     doc.file if doc else None, *pos)])
    if doc is not None:
        data = _plugin_paths_relative_to(data, Path(doc.file).resolve().parent)
    if overrides:
        from .overrides import apply_overrides

        data = apply_overrides(data, overrides, limits=limits)
    try:
        scene = Scene.model_validate(data)
    except ValidationError as exc:
        issues = [_describe(e, data, doc) for e in exc.errors()]
        problems = _partial_semantic_issues(data, exc.errors())
    else:
        issues, problems = [], _semantic_issues(scene)
        if not problems:
            problems = _limit_issues(scene, data, precision, limits)
    issues += [SceneIssue(format_path(p), m, doc.file if doc else None,
                          *((doc.position(p) if doc else None) or (None, None))) for p, m in problems]
    if issues:
        issues = list(dict.fromkeys(issues))  # a short vector is reported once, not per missing item
        if doc is not None:
            issues.sort(key=lambda i: (i.line or 0, i.column or 0))
        raise SceneError(issues)
    if doc is not None and scene.name is None:
        scene = scene.model_copy(update={"name": Path(doc.file).stem})
    return scene


def _limit_issues(scene: Scene, data, precision: str | None, limits: Limits) -> list[tuple[tuple, str]]:
    """What a valid scene may still not ask of this run: values f32 cannot hold, more memory than there is."""
    issues = f32_issues(data) if precision == "f32" else []
    return issues + memory_issues(scene.bodies, precision or "f32", limits)


def _plain(data, nesting: int):
    """A copy of API input with numpy scalars and arrays as Python numbers and lists (``np.int64(4)`` is a
    whole number) and tuples as lists, checked to nest at most ``nesting`` levels deep (which also stops
    a cycle)."""
    import numpy as np

    def convert(value):
        if isinstance(value, np.ndarray):
            return value.tolist()
        if isinstance(value, np.generic):
            return value.item()
        return value

    root = [convert(data)]
    todo = [(root, 0, 0, None)]  # (container, key, depth, trail): convert container[key], queue its items
    while todo:
        holder, key, depth, trail = todo.pop()
        value = holder[key]
        if not isinstance(value, (dict, list, tuple)):
            continue
        if depth >= nesting:
            path = []
            while trail is not None:
                part, trail = trail
                path.append(part)
            shown = format_path(path[::-1][:6]) + ("..." if len(path) > 6 else "")
            raise SceneError([SceneIssue(shown, f"lists and mappings nest more than {nesting} levels deep "
                                                "(limit nesting)")])
        if isinstance(value, dict):
            out = {k: convert(v) for k, v in value.items()}
            keys = list(out)
        else:
            out = [convert(v) for v in value]
            keys = range(len(out))
        todo.extend((out, k, depth + 1, (k, trail) if depth else (k, None)) for k in keys)
        holder[key] = out
    return root[0]


def _relative_to(spec, folder: Path):
    """``./ralston.py[:Class]`` written in a scene file means a file next to the scene, not in the current folder."""
    if not isinstance(spec, str):
        return spec
    file, sep, attr = spec.rpartition(":") if ":" in spec else (spec, "", "")
    if not (file.endswith(".py") or "/" in file) or Path(file).expanduser().is_absolute():
        return spec  # an id or an import path
    return f"{folder / file}{sep}{attr}"


def _plugin_paths_relative_to(data: dict, folder: Path) -> dict:
    """A copy of ``data`` with the plugin file paths (integrator, constraint types) resolved from ``folder``."""
    data = dict(data)
    integrator = data.get("integrator")
    if isinstance(integrator, dict) and "name" in integrator:
        data["integrator"] = {**integrator, "name": _relative_to(integrator["name"], folder)}
    elif integrator is not None:
        data["integrator"] = _relative_to(integrator, folder)
    if isinstance(data.get("constraints"), list):
        data["constraints"] = [{**c, "type": _relative_to(c["type"], folder)} if isinstance(c, dict) and "type" in c
                               else c for c in data["constraints"]]
    return data
