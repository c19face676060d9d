"""Checks a scene needs beyond its schema: indices in range, distinct ends, pins, the plugins it
names (resolved through the registries, their parameters checked), and what this run can hold."""

from __future__ import annotations

import difflib
import inspect
import json
import math
from typing import Any

from pydantic import TypeAdapter, ValidationError

from ..limits import Limits, f32_issues, memory_issues
from .errors import _error_message, _yaml_text
from .models import Body, ConstraintSpec, IntegratorChoice, IntegratorSpec, ParticlesBody, PinGroup, \
    RelaxationSpec, Scene

def _semantic_issues(scene: Scene, data: dict) -> list[tuple[tuple, str]]:
    """Checks that need more than one key or a registry: indices in range, distinct ends, pins, plugins."""
    written = data.get("integrator", scene.integrator.name)   # for the key path of an error: id or mapping
    integrator = scene.integrator.name if isinstance(written, str) else scene.integrator
    return _checks(list(enumerate(scene.bodies)), integrator, list(enumerate(scene.constraints)),
                   list(scene.bodies), scene.relaxation.method) + _camera_issues(scene) + _trail_issues(scene)


def _trail_issues(scene: Scene) -> list[tuple[tuple, str]]:
    if scene.trail is None:
        return []
    n = sum(b.count if hasattr(b, "count") else len(b.particles) for b in scene.bodies)
    return [(("trail", "particles", k), f"particle {p} does not exist (the scene has {n}: 0 to {n - 1})")
            for k, p in enumerate(scene.trail.particles) if p >= n]


def _camera_issues(scene: Scene) -> list[tuple[tuple, str]]:
    follow = scene.camera.follow if scene.camera is not None else False
    names = [o.name for o in scene.obstacles if o.name]
    if isinstance(follow, str) and follow not in names:
        known = ", ".join(repr(n) for n in names) or "none has a name"
        return [(("camera", "follow"), f"no obstacle is named {follow!r} (named obstacles: {known}); "
                                       f"true follows the particles")]
    return []


def _partial_semantic_issues(data: dict, errors: list[dict]) -> list[tuple[tuple, str]]:
    """The checks of :func:`_semantic_issues` on each body, the integrator and each constraint that
    passed pydantic, so a file's errors all come at once."""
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
    method = None
    if not any(loc[:1] == ("relaxation",) for loc in locs):
        method = RelaxationSpec.model_validate(data.get("relaxation") or {}).method
    return _checks(bodies, integrator, valid_items("constraints", TypeAdapter(ConstraintSpec)),
                   [body for _, body in bodies] if complete else None, method)


def _checks(bodies: list[tuple[int, Any]], integrator, constraints: list[tuple[int, ConstraintSpec]],
            all_bodies: list | None, method: str | None):
    issues = [issue for b, body in bodies for issue in _body_issues(b, body)]
    if integrator is not None:
        issues += _integrator_issues(integrator)
    return issues + _constraint_issues(constraints, all_bodies, method)


def _integrator_issues(spec: str | IntegratorSpec) -> list[tuple[tuple, str]]:
    """Resolve the integrator through the registry and check its parameters against its constructor."""
    from ..registry import INTEGRATORS  # (the registry imports the plugin base classes, and Taichi)
    from ..plugin_checks import PluginFault
    from ..plugins import PluginError

    name, params = (spec, {}) if isinstance(spec, str) else (spec.name, spec.params)
    try:
        cls = INTEGRATORS.get(name)
    except PluginFault:
        raise  # found but broken: the plugin's fault (exit 5), not the scene's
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
    model = getattr(cls, "params_model", None)
    if model is not None and not issues:   # values, with the key of each bad one (as for constraints)
        try:
            _validate_params(model, params)
        except ValidationError as exc:
            for error in exc.errors():
                issues.append((("integrator", *error["loc"]), _error_message(error, sorted(model.model_fields))))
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


def _constraint_issues(constraints: list[tuple[int, ConstraintSpec]], bodies: list | None,
                       method: str | None) -> list[tuple[tuple, str]]:
    """Resolve each constraint plugin, check that it offers the relaxation ``method`` (when valid),
    check its parameters against its ``params_model`` and, when every body is valid (``bodies``),
    against the scene with the plugin's ``check_scene``."""
    from ..registry import CONSTRAINTS  # (the registry imports the plugin base classes, and Taichi)
    from ..plugin_checks import PluginFault
    from ..plugins import PluginError

    issues = []
    for k, spec in constraints:
        if spec.type == "relaxation":
            settings = ", ".join(f"{key}: {_yaml_text(value)}" for key, value in spec.params.items())
            issues.append((("constraints", k, "type"), "the relaxation settings are a top-level key now: "
                           f"remove this entry and write 'relaxation: {{{settings}}}'"))
            continue
        try:
            cls = CONSTRAINTS.get(spec.type)
        except PluginFault:
            raise  # found but broken: the plugin's fault (exit 5), not the scene's
        except PluginError as exc:
            issues.append((("constraints", k, "type"), str(exc)))
            continue
        model, params = getattr(cls, "params_model", None), spec.params
        if method is not None and method not in cls.methods:
            issues.append((("constraints", k, "type"),
                           f"constraint '{spec.type}' offers only {' and '.join(cls.methods)} relaxation, "
                           f"not {method} (set relaxation.method to {cls.methods[0]})"))
        if model is not None:
            try:
                params = _validate_params(model, params)
            except ValidationError as exc:
                for error in exc.errors():
                    known = ["type", *sorted(name for name in model.model_fields if name != "type")]
                    message = _error_message(error, known)
                    issues.append((("constraints", k, *error["loc"]), message))
                continue
        if cls is not None and bodies is not None:
            issues += [(("constraints", k, *loc), message) for loc, message in cls.check_scene(params, bodies)]
    return issues


def _validate_params(model, params: dict):
    """A plugin's parameters validated as the JSON they are: YAML lists are JSON arrays, which a strict
    model accepts for a ``tuple[float, float, float]`` (in Python mode strict wants a tuple object)."""
    try:
        text = json.dumps(params, allow_nan=True)
    except (TypeError, ValueError):  # not plain data (a Python caller's object): Python mode
        return model.model_validate(params)
    return model.model_validate_json(text)


def _limit_issues(scene: Scene, data, precision: str | None, limits: Limits) -> list[tuple[tuple, str]]:
    """What a valid scene may still not ask of this run: values f32 cannot hold, more memory than there is."""
    issues = f32_issues(data) if precision == "f32" else []
    return issues + memory_issues(scene.bodies, precision or "f32", limits)
