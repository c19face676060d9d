"""``--set key.path=value`` overrides of scene values from the command line.

A path names mapping keys and list indices separated by dots
(``bodies.0.springs.structural.ks``); the value is read as a YAML 1.2 scalar
(or flow collection), so ``1e-3`` is a number and ``true`` a boolean, exactly
as in a scene file. Missing mappings along the path are created, so
``--set wind.speed=4`` works on a scene without wind.
"""

from __future__ import annotations

import copy

from ..limits import LIMITS, Limits
from .errors import SceneError, SceneIssue
from ..yamlio import YamlError, load_yaml

__all__ = ["parse_override", "apply_overrides"]


def parse_override(text: str, limits: Limits | None = None) -> tuple[tuple, object]:
    """``"bodies.0.mass=2"`` → ``(("bodies", 0, "mass"), 2)``.

    Raises:
        SceneError: for text without ``=``, an empty key, a bad value, or a key or value that nests
            deeper than ``limits.nesting``.
    """
    limits = limits or LIMITS
    key, sep, raw = text.partition("=")
    key = key.strip()
    if not sep or not key or any(not part for part in key.split(".")):
        raise SceneError([SceneIssue("", f"--set '{text[:80]}': expected key.path=value, "
                                         "e.g. --set bodies.0.springs.structural.ks=800")])
    parts = key.split(".")
    if len(parts) > limits.nesting:
        raise SceneError([SceneIssue(".".join(parts[:6]) + "...", f"--set: the key has more than {limits.nesting} "
                                                                  "parts (limit nesting)")])
    path = tuple(int(p) if p.isascii() and p.isdigit() else p for p in parts)
    if not raw.strip():
        return path, None
    try:
        value = load_yaml("--set", text=raw, limits=limits).data
    except YamlError as exc:
        shown = raw if len(raw) <= 60 else raw[:57] + "..."
        raise SceneError([SceneIssue(key, f"--set: cannot read the value '{shown}': {exc.message}")]) from None
    return path, value


def apply_overrides(data, overrides, limits: Limits | None = None) -> object:
    """A copy of the scene ``data`` (plain dicts and lists) with each override applied in order."""
    data = copy.deepcopy(data)
    for text in overrides:
        path, value = parse_override(text, limits)
        key = ".".join(str(p) for p in path)
        node = data
        for depth, part in enumerate(path):
            last = depth == len(path) - 1
            where = ".".join(str(p) for p in path[:depth]) or "the scene"
            if isinstance(node, list):
                if not isinstance(part, int) or not 0 <= part < len(node):
                    raise SceneError([SceneIssue(key, f"--set: {where} is a list of {len(node)} item(s); "
                                                      f"'{part}' is not an index in it")])
            elif isinstance(node, dict):
                if not last and part not in node:
                    node[part] = {}
            else:
                raise SceneError([SceneIssue(key, f"--set: {where} is a single value, it has no '{part}'")])
            if last:
                node[part] = value
            else:
                node = node[part]
    return data
