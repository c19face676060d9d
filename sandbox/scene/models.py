"""The scene schema: pydantic models for every key of a scene file.

The schema is declared once, here, so the checks, the defaults, the JSON Schema and the generated key
reference (``docs/scenes.md``) cannot drift apart. Numbers are strict (a quoted ``"0.01"`` is an
error, not a number) and must be finite; unknown keys are errors. Units are SI: m, kg, s, N.

(Over 400 lines: one model a key family, kept in one file so the schema reads top to bottom as a
scene file does.)
"""

from __future__ import annotations

from typing import Annotated, Any, Literal, Union

from pydantic import BaseModel, ConfigDict, Discriminator, Field, Strict, Tag, field_validator, model_validator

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
    tear_at: PositiveFloat | None = Field(None, description="the spring breaks for good once its strain "
                                          "(|d| - l0) / l0 exceeds this (0.5: stretched to 1.5 l0)")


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
    tear_at: PositiveFloat | None = Field(None, description="the spring breaks for good once its strain "
                                          "(|d| - l0) / l0 exceeds this (0.5: stretched to 1.5 l0)")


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
    """Collision parameters shared by every obstacle (see :mod:`sandbox.collision`)."""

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
    type: str = Field(description="constraint id ('distance'), 'package.module:Class' or './file.py:Class' "
                                  "(see 'cloth-sandbox plugins')")

    @property
    def params(self) -> dict[str, Any]:
        return dict(self.model_extra or {})


class RelaxationSpec(_Spec):
    """How the position constraints are solved each step (iterated relaxation)."""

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
    follow: Bool | str = Field(False, description="true: move with the centre of the particles (a subject "
                               "that travels), keeping the offset and the direction; an obstacle's name: "
                               "ride along with it, turning as it turns (the cape's runner)")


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


class TrailSpec(_Spec):
    """The recent path of chosen particles, drawn in the viewer and the video."""

    particles: list[Annotated[int, Strict(), Field(ge=0)]] = Field(
        min_length=1, max_length=64, description="global particle indices (bodies in order, from 0)")
    frames: Annotated[int, Strict(), Field(ge=2, le=100_000)] = Field(
        240, description="how many of the last shown frames the path keeps")


class Scene(_Spec):
    """A complete scene: global settings and the bodies to simulate."""

    name: str | None = Field(None, description="shown in captions and window titles")
    dt: PositiveFloat = Field(description="time step [s]")
    gravity: Vec3 = Field((0.0, -9.81, 0.0), description="gravitational acceleration [m/s^2]")
    drag: NonNegativeFloat = Field(0.0, description="linear air drag, f = -drag v [N s/m]")
    integrator: IntegratorChoice = Field(
        "symplectic_euler", validate_default=True, description="integrator id ('rk4'), 'package.module:Class', './file.py' or "
                                        "'./file.py:Class' (relative to the scene file), or a mapping "
                                        "{name: ..., parameter: value} (see 'cloth-sandbox plugins')")
    bodies: list[Body] = Field(min_length=1, description="what to simulate: cloths and free particles")
    camera: CameraSpec | None = Field(None, description="initial viewer and video camera")
    wind: WindSpec | None = Field(None, description="moving air acting on every free particle")
    obstacles: list[Obstacle] = Field(default_factory=list, description="spheres, planes, boxes and capsules "
                                      "the particles collide with")
    constraints: list[ConstraintSpec] = Field(
        default_factory=list, description="position constraints, applied in this order after each step "
                                          "(obstacle collisions last)")
    relaxation: RelaxationSpec = Field(default_factory=RelaxationSpec,
                                       description="how the constraints are solved: iterations, method, tolerance")
    trail: TrailSpec | None = Field(None, description="draw the recent path of these particles (--trail)")

    @field_validator("integrator", mode="before")
    @classmethod
    def _integrator_name_is_text(cls, value):
        if isinstance(value, dict) and "name" not in value:
            raise ValueError("an integrator mapping needs a 'name'")
        return value

    @field_validator("integrator", mode="after")
    @classmethod
    def _integrator_as_mapping(cls, value):
        # one form after validation: an id alone is the mapping {name: id}
        return IntegratorSpec(name=value) if isinstance(value, str) else value
