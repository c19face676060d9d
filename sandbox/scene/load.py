"""Loading a scene: YAML or a dict → overrides → validation → a frozen :class:`Scene`, with plugin
paths in a scene file resolved against the scene's folder."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from pydantic import ValidationError

from ..limits import LIMITS, Limits
from ..yamlio import YamlError, load_yaml
from .checks import _limit_issues, _partial_semantic_issues, _semantic_issues
from .errors import SceneError, SceneIssue, _describe, format_path
from .models import Scene
from .overrides import apply_overrides

def load_scene(source: Scene | dict | str | Path, overrides=(), *, precision: str | None = None,
               limits: Limits | None = None) -> Scene:
    """Load and validate a scene.

    Args:
        source: a YAML file path, a dict of the same structure, or a ``Scene``.
        overrides: ``"key.path=value"`` texts applied before validation
            (see :mod:`sandbox.scene.overrides`); not with a ``Scene``.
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
            raise SceneError([SceneIssue("", f"cannot read scene file {Path(source).absolute()}: {exc.strerror}",
                                         str(source))]) from None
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
        data = apply_overrides(data, overrides, limits=limits)
    try:
        scene = Scene.model_validate(data)
    except ValidationError as exc:
        issues = [_describe(e, data, doc) for e in exc.errors()]
        problems = _partial_semantic_issues(data, exc.errors())
    else:
        issues, problems = [], _semantic_issues(scene, data)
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


def _plain(data, nesting: int):
    """A copy of API input with numpy scalars and arrays as Python numbers and lists (``np.int64(4)`` is a
    whole number) and tuples as lists, checked to nest at most ``nesting`` levels deep (which also stops
    a cycle)."""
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
