"""Scene errors: :class:`SceneIssue`, :class:`SceneError`, and pydantic's errors translated into
messages that say where (file, line, key path), what was found and what was expected."""

from __future__ import annotations

import difflib
import math
import re
import types
import typing
from typing import Annotated, Any, Union

from pydantic import BaseModel

from ..yamlio import YamlDocument
from .models import INTEGRATOR_TAGS, PIN_TAGS, Scene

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


def _union_tags(node_type) -> list[str]:
    """The ``type`` values that select the members of a discriminated union (``['sphere', 'plane', ...]``)."""
    node_type = _strip_annotated(node_type)
    if typing.get_origin(node_type) in (Union, types.UnionType):   # (an optional union nests one)
        return [tag for member in typing.get_args(node_type) for tag in _union_tags(member)]
    if isinstance(node_type, type) and issubclass(node_type, BaseModel) and "type" in node_type.model_fields:
        return list(typing.get_args(node_type.model_fields["type"].annotation))
    return []


def _annotation_at(path, data, pick: bool = True):
    """The schema type of the value at ``path`` in ``data`` (``None`` where it cannot be told); with
    ``pick=False`` a union stays a union instead of the member ``data`` selects."""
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
    return _unwrap(node_type, data) if pick else node_type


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
        tags = ", ".join(repr(tag) for tag in _union_tags(_annotation_at(path, data, pick=False)))
        message = f"missing 'type'; expected one of {tags}" if tags else "missing 'type'"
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
