"""YAML reading with YAML 1.2 scalars, duplicate-key errors and source positions.

PyYAML's default resolver implements YAML 1.1, where ``1e-3`` is a string and
``on``/``no`` are booleans. Scene files are written by hand, so we resolve
scalars by the YAML 1.2 core schema instead and keep the line and column of
every key and item, which lets validation errors point at the file position.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

import yaml

__all__ = ["YamlDocument", "YamlError", "load_yaml"]

Position = tuple[int, int]  # (line, column), both 1-based
KeyPath = tuple  # ("bodies", 0, "springs", "ks")


class YamlError(ValueError):
    """A syntax-level problem in a YAML file: bad YAML, duplicate key, empty file."""

    def __init__(self, message: str, file: str | None = None, line: int | None = None,
                 column: int | None = None, path: KeyPath = ()):
        self.message, self.file, self.line, self.column, self.path = message, file, line, column, path
        where = ":".join(str(p) for p in (file or "<scene>", line, column) if p is not None)
        super().__init__(f"{where}: {message}")


class _Loader12(yaml.SafeLoader):
    """SafeLoader with YAML 1.2 core-schema resolution of ints, floats and bools."""


_Loader12.yaml_implicit_resolvers = {
    ch: [(tag, rx) for tag, rx in resolvers
         if tag not in ("tag:yaml.org,2002:float", "tag:yaml.org,2002:int", "tag:yaml.org,2002:bool")]
    for ch, resolvers in yaml.SafeLoader.yaml_implicit_resolvers.items()
}
_Loader12.add_implicit_resolver(
    "tag:yaml.org,2002:bool", re.compile(r"^(?:true|True|TRUE|false|False|FALSE)$"), list("tTfF"))
_Loader12.add_implicit_resolver(
    "tag:yaml.org,2002:int", re.compile(r"^(?:[-+]?[0-9]+|0o[0-7]+|0x[0-9a-fA-F]+)$"),
    list("-+0123456789"))
_Loader12.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^(?:[-+]?(?:\.[0-9]+|[0-9]+(?:\.[0-9]*)?)(?:[eE][-+]?[0-9]+)?"
               r"|[-+]?\.(?:inf|Inf|INF)|\.(?:nan|NaN|NAN))$"),
    list("-+0123456789."))


def _construct_int(loader, node):
    text = loader.construct_scalar(node)
    if text.startswith("0o"):
        return int(text[2:], 8)
    return int(text, 0) if text.startswith("0x") else int(text)


_Loader12.add_constructor("tag:yaml.org,2002:int", _construct_int)


@dataclass
class YamlDocument:
    """Plain data (dicts, lists, scalars) with the source position of every key path."""

    data: object
    file: str | None = None
    positions: dict[KeyPath, Position] = field(default_factory=dict)

    def position(self, path: KeyPath) -> Position | None:
        """The position of ``path``, or of its nearest ancestor that has one."""
        path = tuple(path)
        while path not in self.positions and path:
            path = path[:-1]
        return self.positions.get(path)


def _mark(node) -> Position:
    return node.start_mark.line + 1, node.start_mark.column + 1


def _build(loader, node, path, positions, file):
    if isinstance(node, yaml.MappingNode):
        out = {}
        for key_node, value_node in node.value:
            if key_node.tag == "tag:yaml.org,2002:merge":
                raise YamlError("merge keys ('<<') are not supported in scene files", file,
                                *_mark(key_node), path)
            key = _build(loader, key_node, path, {}, file)
            if not isinstance(key, (str, int, float, bool)):
                raise YamlError("mapping keys must be plain scalars", file, *_mark(key_node), path)
            if key in out:
                first = positions.get(path + (key,))
                at = f" (first defined on line {first[0]})" if first else ""
                raise YamlError(f"duplicate key '{key}'{at}", file, *_mark(key_node), path + (key,))
            positions[path + (key,)] = _mark(key_node)
            out[key] = _build(loader, value_node, path + (key,), positions, file)
        return out
    if isinstance(node, yaml.SequenceNode):
        items = []
        for index, item in enumerate(node.value):
            positions[path + (index,)] = _mark(item)
            items.append(_build(loader, item, path + (index,), positions, file))
        return items
    return loader.construct_object(node, deep=True)


_UNCLOSED = {"flow sequence": "is a ']' missing?", "flow mapping": "is a '}' missing?",
             "quoted scalar": "is a closing quote missing?"}


def _syntax_message(exc: yaml.MarkedYAMLError) -> str:
    """PyYAML's message with where the unclosed bracket or quote began and a hint at the usual cause."""
    message = f"invalid YAML: {exc.problem or exc.context}"
    if exc.problem and exc.context and exc.context_mark is not None:
        hint = next((h for what, h in _UNCLOSED.items() if what in exc.context), "")
        message += f" ({exc.context} that starts on line {exc.context_mark.line + 1}{': ' + hint if hint else ''})"
    if "'\\t'" in (exc.problem or ""):
        message += "; indent with spaces, YAML does not allow tabs"
    elif "mapping values are not allowed" in (exc.problem or ""):
        message += "; check the indentation of this line, or quote a value that contains ': '"
    return message


def _bad_character(exc, text: str, file: str) -> YamlError:
    line = text[:exc.position].count("\n") + 1
    column = exc.position - (text.rfind("\n", 0, exc.position) + 1) + 1
    return YamlError(f"the file contains a control character YAML does not allow "
                     f"(code {exc.character if isinstance(exc.character, int) else ord(exc.character)}); remove it",
                     file, line, column)


def load_yaml(source: str | Path, *, text: str | None = None) -> YamlDocument:
    """Read a YAML file (or ``text`` attributed to ``source``) into a :class:`YamlDocument`.

    Raises:
        YamlError: on a syntax error, a duplicate key, or an empty document.
        OSError: if the file cannot be read.
    """
    file = str(source)
    if text is None:
        raw = Path(source).read_bytes()
        try:
            text = raw.decode("utf-8")
        except UnicodeDecodeError as exc:
            line = raw[:exc.start].count(b"\n") + 1
            raise YamlError(f"the file is not UTF-8 text (byte 0x{raw[exc.start]:02x}); save it as UTF-8",
                            file, line, None) from None
    try:
        loader = _Loader12(text)  # the reader checks the characters as it is made
    except yaml.reader.ReaderError as exc:
        raise _bad_character(exc, text, file) from None
    try:
        node = loader.get_single_node()
        if node is None:
            raise YamlError("the file is empty; a scene is a mapping with at least 'dt' and 'bodies'",
                            file, 1, 1)
        positions: dict[KeyPath, Position] = {(): _mark(node)}
        data = _build(loader, node, (), positions, file)
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        line, col = (mark.line + 1, mark.column + 1) if mark else (None, None)
        raise YamlError(_syntax_message(exc), file, line, col) from None
    except yaml.reader.ReaderError as exc:
        raise _bad_character(exc, text, file) from None
    finally:
        loader.dispose()
    return YamlDocument(data, file, positions)
