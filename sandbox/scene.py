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
import typing
from pathlib import Path
from typing import Annotated, Any, Literal, Union

from pydantic import BaseModel, ConfigDict, Field, Strict, ValidationError, field_validator

from .yamlio import YamlDocument, YamlError, load_yaml

__all__ = [
    "Scene", "SceneError", "SceneIssue", "load_scene",
    "ParticlesBody", "ClothBody", "ParticleSpec", "SpringSpec", "SpringFamily", "ClothSprings",
    "IntegratorSpec", "CameraSpec", "WindSpec",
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
    name: str = Field(description="registered id, 'package.module:Class' or './file.py:Class'")

    @property
    def params(self) -> dict[str, Any]:
        return dict(self.model_extra or {})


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
    name: str | None = None
    particles: list[ParticleSpec] = Field(min_length=1)
    springs: list[SpringSpec] = Field(default_factory=list)


class SpringFamily(_Spec):
    ks: PositiveFloat = Field(description="stiffness [N/m] (hooke) or [N] (strain)")
    kd: NonNegativeFloat = Field(0.0, description="damping coefficient [N s/m]")
    model: SpringModel = "hooke"


class ClothSprings(_Spec):
    structural: SpringFamily = SpringFamily(ks=2000.0, kd=0.5)
    shear: SpringFamily = SpringFamily(ks=500.0, kd=0.2)
    bending: SpringFamily = SpringFamily(ks=100.0, kd=0.05)


PIN_NAMES = ("top_left", "top_right", "bottom_left", "bottom_right",
             "top_edge", "bottom_edge", "left_edge", "right_edge")
PinName = Literal[PIN_NAMES]
PinIndex = Annotated[int, Strict(), Field(ge=0)]


class PinGroup(_Spec):
    """Pins that move together along a kinematic ``motion`` (a cape's top edge on a moving anchor)."""

    at: Union[PinName, PinIndex, list[Union[PinName, PinIndex]]] = Field(
        description="a corner or edge name, a particle index, or a list of them")
    motion: Motion | None = Field(None, description="path of the pinned particles; none: they stay put")

    @property
    def items(self) -> list:
        return list(self.at) if isinstance(self.at, list) else [self.at]


class ClothBody(_Spec):
    """A rectangular grid of particles with structural, shear and bending springs.

    Particles are numbered row-major from the top-left corner: index 0 is
    top-left, ``nx - 1`` top-right, ``nx * (ny - 1)`` bottom-left.
    """

    type: Literal["cloth"]
    name: str | None = None
    size: tuple[PositiveFloat, PositiveFloat] = Field((1.0, 1.0), description="width and height [m]")
    resolution: tuple[Annotated[int, Strict(), Field(ge=2)], Annotated[int, Strict(), Field(ge=2)]] = Field(
        (32, 32), description="particles per side [nx, ny]")
    mass: PositiveFloat = Field(1.0, description="total mass [kg]")
    position: Vec3 = Field((0.0, 0.0, 0.0), description="centre [m]")
    orientation: Literal["vertical", "horizontal"] = Field(
        "vertical", description="vertical: in the x-y plane; horizontal: in the x-z plane")
    springs: ClothSprings = ClothSprings()
    pins: list[Union[PinName, PinIndex, PinGroup]] = Field(
        default_factory=list, description="pinned particles: a corner or edge name, a particle index, or a "
                                          "mapping {at: ..., motion: ...} for pins that follow a motion")

    @property
    def count(self) -> int:
        return self.resolution[0] * self.resolution[1]


Body = Annotated[Union[ParticlesBody, ClothBody], Field(discriminator="type")]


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
    integrator: Union[str, IntegratorSpec] = Field("symplectic_euler", description="integrator id or mapping")
    bodies: list[Body] = Field(min_length=1)
    camera: CameraSpec | None = Field(None, description="initial viewer and video camera")
    wind: WindSpec | None = Field(None, description="moving air acting on every free particle")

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

    def replace(self, **changes) -> "Scene":
        """A copy with top-level keys replaced, validated again."""
        return Scene.model_validate({**self.model_dump(exclude_unset=True), **changes})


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
        if isinstance(node, list) and isinstance(part, int) and part < len(node):
            node = node[part]
        elif isinstance(node, dict) and part in node:
            node = node[part]
        else:
            node = None
        path.append(part)
    return tuple(path)


def _model_at(path, data) -> type[BaseModel] | None:
    """The schema model that holds the mapping at ``path`` (for did-you-mean)."""
    node_type: Any = Scene
    for part in (*path, None):
        while typing.get_origin(node_type) is Annotated:
            node_type = typing.get_args(node_type)[0]
        if typing.get_origin(node_type) is Union and isinstance(data, dict):
            members = [m for m in typing.get_args(node_type)
                       if isinstance(m, type) and issubclass(m, BaseModel) and "type" in m.model_fields
                       and typing.get_args(m.model_fields["type"].annotation) == (data.get("type"),)]
            node_type = members[0] if members else None
        if part is None:
            break
        if isinstance(part, int):
            args = typing.get_args(node_type)
            node_type = args[0] if args else None
        elif isinstance(node_type, type) and issubclass(node_type, BaseModel):
            info = node_type.model_fields.get(part)
            node_type = info.annotation if info else None
        else:
            return None
        data = data[part] if isinstance(data, (dict, list)) and _has(data, part) else None
    return node_type if isinstance(node_type, type) and issubclass(node_type, BaseModel) else None


def _has(container, key) -> bool:
    return key in container if isinstance(container, dict) else 0 <= key < len(container)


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
        "too_short": f"expected at least {ctx.get('min_length')} item(s)",
        "too_long": f"expected at most {ctx.get('max_length')} item(s)",
        "tuple_type": "expected a list",
        "list_type": "expected a list",
        "dict_type": "expected a mapping",
        "model_type": "expected a mapping",
        "literal_error": f"expected one of {ctx.get('expected')}",
        "union_tag_invalid": f"unknown type; expected one of {ctx.get('expected_tags')}",
        "union_tag_not_found": "missing 'type'; expected one of 'particles', 'cloth'",
    }
    return messages.get(kind, error["msg"])


def _describe(error: dict, data, doc: YamlDocument | None) -> SceneIssue:
    path = _data_path(data, error["loc"])
    message = _expected(error)
    if error["type"] == "extra_forbidden":
        model = _model_at(path[:-1], data)
        known = sorted(model.model_fields) if model else []
        close = difflib.get_close_matches(str(path[-1]), known, n=1)
        message = f"unknown key '{path[-1]}'" + (f"; did you mean '{close[0]}'?" if close else "")
        if known:
            message += f" (allowed: {', '.join(known)})"
    elif "input" in error and error["type"] not in ("missing", "union_tag_not_found"):
        message += f", found {error['input']!r}"
    pos = doc.position(path) if doc else None
    return SceneIssue(format_path(path), message, doc.file if doc else None, *(pos or (None, None)))


def _semantic_issues(scene: Scene) -> list[tuple[tuple, str]]:
    """Checks that need more than one key: indices in range, distinct ends, pins."""
    issues = []
    for b, body in enumerate(scene.bodies):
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
                    if sum((a - c) ** 2 for a, c in zip(pi, pj)) == 0.0:
                        issues.append((("bodies", b, "springs", s),
                                       "the ends start at the same position: give a rest_length"))
        else:
            for p, pin in enumerate(body.pins):
                if isinstance(pin, int) and pin >= body.count:
                    issues.append((("bodies", b, "pins", p),
                                   f"particle index {pin} out of range (cloth has {body.count})"))
    return issues


def load_scene(source: Scene | dict | str | Path, overrides=()) -> Scene:
    """Load and validate a scene.

    Args:
        source: a YAML file path, a dict of the same structure, or a ``Scene``.
        overrides: ``"key.path=value"`` texts applied before validation
            (see :mod:`sandbox.overrides`); not with a ``Scene``.

    Returns:
        The frozen, validated scene.

    Raises:
        SceneError: listing every problem, each with its key path (and file,
            line and column when read from a file).
    """
    if isinstance(source, Scene) and not overrides:
        return source
    if isinstance(source, Scene):
        source = source.model_dump(exclude_unset=True)
    doc = None
    if isinstance(source, (str, Path)):
        try:
            doc = load_yaml(source)
        except YamlError as exc:
            raise SceneError([SceneIssue(format_path(exc.path), exc.message, exc.file, exc.line,
                                         exc.column)]) from None
        except OSError as exc:
            raise SceneError([SceneIssue("", f"cannot read scene file: {exc.strerror}", str(source))]) from None
        data = doc.data
    else:
        data = source
    if not isinstance(data, dict):
        pos = doc.position(()) if doc else (None, None)
        raise SceneError([SceneIssue("", f"a scene must be a mapping of keys, found {type(data).__name__}",
                                     doc.file if doc else None, *pos)])
    if overrides:
        from .overrides import apply_overrides

        data = apply_overrides(data, overrides)
    try:
        scene = Scene.model_validate(data)
    except ValidationError as exc:
        raise SceneError([_describe(e, data, doc) for e in exc.errors()]) from None
    problems = _semantic_issues(scene)
    if problems:
        raise SceneError([SceneIssue(format_path(p), m, doc.file if doc else None,
                                     *((doc.position(p) if doc else None) or (None, None)))
                          for p, m in problems])
    if doc is not None and scene.name is None:
        scene = scene.model_copy(update={"name": Path(doc.file).stem})
    return scene
