"""YAML reading with YAML 1.2 scalars, duplicate-key errors and source positions.

PyYAML's default resolver implements YAML 1.1, where ``1e-3`` is a string and
``on``/``no`` are booleans. Scene files are written by hand, so we resolve
scalars by the YAML 1.2 core schema instead and keep the line and column of
every key and item, which lets validation errors point at the file position.

The data is built from the parser's events without recursion, with libyaml's
parser where PyYAML has it (a 100,000-particle list reads in seconds, not
half a minute). A file is input from anywhere, so what it can make the reader
do is bounded (:mod:`sandbox.limits`): its size, the nesting depth, and what
its aliases expand to (nine nested aliases in 500 bytes would otherwise make
gigabytes), each checked before the memory is taken.
"""

from __future__ import annotations

import copy
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from .limits import LIMITS, Limits, format_bytes

__all__ = ["YamlDocument", "YamlError", "load_yaml"]

Position = tuple[int, int]  # (line, column), both 1-based
KeyPath = tuple  # ("bodies", 0, "springs", "ks")


class YamlError(ValueError):
    """A syntax-level problem in a YAML file: bad YAML, duplicate key, empty file, a limit exceeded."""

    def __init__(self, message: str, file: str | None = None, line: int | None = None,
                 column: int | None = None, path: KeyPath = ()):
        self.message, self.file, self.line, self.column, self.path = message, file, line, column, path
        where = ":".join(str(p) for p in (file or "<scene>", line, column) if p is not None)
        super().__init__(f"{where}: {message}")


class _Loader12(yaml.SafeLoader):
    """SafeLoader with YAML 1.2 core-schema resolution of ints, floats and bools."""


_Loader12.yaml_implicit_resolvers = {  # YAML 1.2 core: no 1.1 timestamps and no '=' value key either
    ch: [(tag, rx) for tag, rx in resolvers
         if tag.rpartition(":")[2] not in ("float", "int", "bool", "timestamp", "value")]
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


def _int_text(text: str) -> int:
    if text.startswith("0o"):
        return int(text[2:], 8)
    return int(text, 0) if text.startswith("0x") else int(text)


_SPECIAL_FLOATS = {".inf": math.inf, "+.inf": math.inf, "-.inf": -math.inf, ".nan": math.nan}


def _float_text(text: str) -> float:
    if "." in text[:2]:  # .inf, -.inf, .nan in any case
        special = _SPECIAL_FLOATS.get(text.lower())
        if special is not None:
            return special
    return float(text)


def _construct_int(loader, node):
    return _int_text(loader.construct_scalar(node))


_Loader12.add_constructor("tag:yaml.org,2002:int", _construct_int)

if getattr(yaml, "__with_libyaml__", False):
    class _CLoader12(yaml.CSafeLoader):
        """The same resolution on libyaml's parser, about 20 times faster on a long particle list."""

    _CLoader12.yaml_implicit_resolvers = _Loader12.yaml_implicit_resolvers
    _CLoader12.add_constructor("tag:yaml.org,2002:int", _construct_int)
    _LOADER = _CLoader12
else:  # pragma: no cover - PyYAML without its C extension
    _LOADER = _Loader12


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


def _mark(event) -> Position:
    return event.start_mark.line + 1, event.start_mark.column + 1


_SCALAR_TAGS = {f"tag:yaml.org,2002:{t}" for t in ("str", "int", "float", "bool", "null", "binary")}
_TEXT_TO_VALUE = {"tag:yaml.org,2002:str": str, "tag:yaml.org,2002:int": _int_text,
                  "tag:yaml.org,2002:float": _float_text}  # the common tags without a node object
_COLLECTION_TAGS = {None, "!", "tag:yaml.org,2002:map", "tag:yaml.org,2002:seq"}
_MERGE = "tag:yaml.org,2002:merge"
_NO_KEY = object()


def _too_deep(limits: Limits) -> str:
    return (f"lists and mappings nest more than {limits.nesting} levels deep here "
            "(limit nesting; raise it with --limit nesting=N)")


class _Open:
    """A list or mapping whose end event has not come yet."""

    __slots__ = ("value", "path", "anchor", "size", "key", "log_start")

    def __init__(self, value, path, anchor, log_start):
        self.value, self.path, self.anchor, self.log_start = value, path, anchor, log_start
        self.size, self.key = 1, _NO_KEY


class _Builder:
    """Plain data from the parser's events, one event at a time (no recursion, so no depth makes it crash).

    Each alias is a copy of its anchor's value, as if written out, and counts what it expands to; the
    nesting depth is counted as lists and mappings open. Both stop at their limit before the memory
    is taken.
    """

    def __init__(self, loader, file: str | None, limits: Limits):
        self.loader, self.file, self.limits = loader, file, limits
        self.positions: dict[KeyPath, Position] = {}
        self.log: list[tuple[KeyPath, Position]] = []   # positions in order, to copy along with an alias
        self.anchors: dict[str, tuple] = {}             # name -> (value, size, path, positions inside)
        self.started: dict[str, Position] = {}          # every anchor seen, to report a second one
        self.stack: list[_Open] = []
        self.open_anchors = 0                           # anchored collections open: log positions meanwhile
        self.expanded = 0
        self.root = _NO_KEY
        self.tags: dict[tuple, str] = {}                # resolved tags of plain scalars seen

    def error(self, message: str, event, path=()) -> YamlError:
        return YamlError(message, self.file, *_mark(event), path)

    def record(self, path, position):
        self.positions[path] = position
        if self.open_anchors:
            self.log.append((path, position))

    def begin(self, event, collection: bool):
        """The path of the node ``event`` starts; None for a mapping key."""
        if not self.stack:
            self.record((), _mark(event))
            return ()
        top = self.stack[-1]
        if isinstance(top.value, list):
            path = top.path + (len(top.value),)
            self.record(path, _mark(event))
            return path
        if top.key is _NO_KEY:
            if collection:
                raise self.error("mapping keys must be plain scalars", event, top.path)
            return None
        return top.path + (top.key,)

    def anchor(self, event):
        name = event.anchor
        if name is not None:
            if name in self.started:
                raise self.error(f"the anchor '&{name}' is defined twice (first on line {self.started[name][0]})",
                                 event)
            self.started[name] = _mark(event)

    def add(self, value, size: int, event, is_key_ok: bool):
        if not self.stack:
            self.root = value
            return
        top = self.stack[-1]
        top.size += size
        if isinstance(top.value, list):
            top.value.append(value)
        elif top.key is _NO_KEY:
            if not is_key_ok or not isinstance(value, (str, int, float, bool)):
                raise self.error("mapping keys must be plain scalars", event, top.path)
            if value in top.value:
                first = self.positions.get(top.path + (value,))
                at = f" (first defined on line {first[0]})" if first else ""
                raise self.error(f"duplicate key '{value}'{at}", event, top.path + (value,))
            top.key = value
            self.record(top.path + (value,), _mark(event))
        else:
            top.value[top.key] = value
            top.key = _NO_KEY

    def scalar(self, event):
        path = self.begin(event, collection=False)
        self.anchor(event)
        tag = event.tag
        if tag is None or tag == "!":
            key = (event.value, event.implicit)
            tag = self.tags.get(key)
            if tag is None:
                tag = self.loader.resolve(yaml.ScalarNode, event.value, event.implicit)
                if len(self.tags) < 100_000:
                    self.tags[key] = tag
        is_key = path is None
        if tag == _MERGE:
            if is_key:
                raise self.error("merge keys ('<<') are not supported in scene files", event, self.stack[-1].path)
            tag = "tag:yaml.org,2002:str"
        if tag not in _SCALAR_TAGS:
            raise self.error(f"the tag '{event.tag}' is not supported in scene files", event, path or ())
        try:
            fast = _TEXT_TO_VALUE.get(tag)
            if fast is not None:
                value = fast(event.value)
            else:
                node = yaml.ScalarNode(tag, event.value, event.start_mark, event.end_mark, event.style)
                value = self.loader.yaml_constructors[tag](self.loader, node)
        except (ValueError, OverflowError) as exc:  # e.g. an integer of more than 4300 digits
            raise self.error(f"cannot read the value '{event.value[:40]}': {exc}", event, path or ()) from None
        if event.anchor is not None:
            self.anchors[event.anchor] = (value, 1, path or (), [])
        self.add(value, 1, event, is_key_ok=True)

    def alias(self, event):
        path = self.begin(event, collection=False)
        name = event.anchor
        if name not in self.anchors:
            if name in self.started:
                raise self.error(f"the alias '*{name}' is inside the list or mapping it names", event, path or ())
            raise self.error(f"unknown alias '*{name}'; define '&{name}' before it", event, path or ())
        value, size, anchor_path, inside = self.anchors[name]
        self.expanded += size
        if self.expanded > self.limits.alias_values:
            raise self.error(f"aliases expand to more than {self.limits.alias_values} values in this file "
                             "(limit alias_values; raise it with --limit alias_values=N)", event, path or ())
        if path is not None:
            for rel, position in inside:
                self.record(path + rel[len(anchor_path):], position)
        self.add(copy.deepcopy(value), size, event, is_key_ok=not isinstance(value, (dict, list)))

    def start(self, event, empty):
        path = self.begin(event, collection=True)
        if len(self.stack) >= self.limits.nesting:
            raise self.error(_too_deep(self.limits), event, path)
        if event.tag not in _COLLECTION_TAGS:
            raise self.error(f"the tag '{event.tag}' is not supported in scene files", event, path)
        self.anchor(event)
        self.stack.append(_Open(empty, path, event.anchor, len(self.log)))
        self.open_anchors += event.anchor is not None

    def end(self, event):
        done = self.stack.pop()
        if done.anchor is not None:
            self.open_anchors -= 1
            self.anchors[done.anchor] = (done.value, done.size, done.path, self.log[done.log_start:])
            if not self.open_anchors:
                del self.log[:]
        self.add(done.value, done.size, event, is_key_ok=False)

    def read(self):
        """The document's data, or ``_NO_KEY`` for a stream without one."""
        loader = self.loader
        loader.get_event()  # stream start
        if loader.check_event(yaml.StreamEndEvent):
            return _NO_KEY
        loader.get_event()  # document start
        handlers = {yaml.ScalarEvent: self.scalar, yaml.MappingStartEvent: lambda e: self.start(e, {}),
                    yaml.SequenceStartEvent: lambda e: self.start(e, []), yaml.MappingEndEvent: self.end,
                    yaml.SequenceEndEvent: self.end, yaml.AliasEvent: self.alias}
        while True:
            event = loader.get_event()
            if type(event) is yaml.DocumentEndEvent:
                break
            handlers[type(event)](event)
        if not loader.check_event(yaml.StreamEndEvent):
            raise self.error("the file holds a second YAML document ('---'); a scene is one document",
                             loader.peek_event())
        return self.root


_UNCLOSED = {"flow sequence": "is a ']' missing?", "flow mapping": "is a '}' missing?",
             "quoted scalar": "is a closing quote missing?"}


def _syntax_message(exc: yaml.MarkedYAMLError, text: str) -> str:
    """The parser's message with where the unclosed bracket or quote began and a hint at the usual cause."""
    message = f"invalid YAML: {exc.problem or exc.context}"
    if exc.problem and exc.context and exc.context_mark is not None:
        hint = next((h for what, h in _UNCLOSED.items() if what in exc.context), "")
        message += f" ({exc.context} that starts on line {exc.context_mark.line + 1}{': ' + hint if hint else ''})"
    if "cannot start any token" in (exc.problem or "") and _character_at(text, exc.problem_mark) == "\t":
        message += "; indent with spaces, YAML does not allow tabs"
    elif "mapping values are not allowed" in (exc.problem or ""):
        message += "; check the indentation of this line, or quote a value that contains ': '"
    return message


def _character_at(text: str, mark) -> str:
    if mark is None:
        return ""
    lines = text.split("\n")
    line = lines[mark.line] if 0 <= mark.line < len(lines) else ""
    return line[mark.column] if 0 <= mark.column < len(line) else ""


_NOT_PRINTABLE = yaml.reader.Reader.NON_PRINTABLE  # what YAML forbids in a file, as PyYAML's reader checks it


def _bad_character(text: str, file: str) -> YamlError | None:
    found = _NOT_PRINTABLE.search(text)
    if found is None:
        return None
    position = found.start()
    line = text.count("\n", 0, position) + 1
    column = position - (text.rfind("\n", 0, position) + 1) + 1
    return YamlError(f"the file contains a control character YAML does not allow (code {ord(found.group())}); "
                     "remove it", file, line, column)


def _read_limited(source: str | Path, limit: int) -> bytes:
    with open(source, "rb") as f:  # at most limit + 1 bytes: a device or a huge file is not read whole
        raw = f.read(limit + 1)
    if len(raw) > limit:
        raise YamlError(f"the file is larger than {format_bytes(limit)} (limit scene_bytes; raise it with "
                        f"--limit scene_bytes=N)", str(source))
    return raw


def load_yaml(source: str | Path, *, text: str | None = None, limits: Limits | None = None) -> YamlDocument:
    """Read a YAML file (or ``text`` attributed to ``source``) into a :class:`YamlDocument`.

    ``limits`` (default :data:`sandbox.limits.LIMITS`) bounds the file size, the nesting depth and
    what aliases expand to; each is checked before the memory is taken.

    Raises:
        YamlError: on a syntax error, a duplicate key, an empty document or a limit exceeded.
        OSError: if the file cannot be read.
    """
    limits = limits or LIMITS
    file = str(source)
    if text is None:
        raw = _read_limited(source, limits.scene_bytes)
        try:
            text = raw.decode("utf-8")
        except UnicodeDecodeError as exc:
            line = raw[:exc.start].count(b"\n") + 1
            raise YamlError(f"the file is not UTF-8 text (byte 0x{raw[exc.start]:02x}); save it as UTF-8",
                            file, line, None) from None
    elif len(text) > limits.scene_bytes:
        raise YamlError(f"the text is longer than {format_bytes(limits.scene_bytes)} (limit scene_bytes)", file)
    bad = _bad_character(text, file)
    if bad is not None:
        raise bad
    loader = _LOADER(text)
    builder = _Builder(loader, file, limits)
    try:
        data = builder.read()
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        line, col = (mark.line + 1, mark.column + 1) if mark else (None, None)
        if "maximum nesting depth" in (exc.problem or ""):  # libyaml's own bound (1000), met while scanning ahead
            raise YamlError(_too_deep(limits), file, line, col) from None
        raise YamlError(_syntax_message(exc, text), file, line, col) from None
    except yaml.reader.ReaderError as exc:  # the characters were checked above; the parser may still object
        raise YamlError(f"invalid YAML: {exc}", file) from None
    finally:
        loader.dispose()
    if data is _NO_KEY:
        raise YamlError("the file is empty; a scene is a mapping with at least 'dt' and 'bodies'", file, 1, 1)
    return YamlDocument(data, file, builder.positions)
