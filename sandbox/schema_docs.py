"""The scene schema for editors (JSON Schema) and for people (``docs/scenes.md``).

Both come from the pydantic models in :mod:`sandbox.scene`, so neither can
drift from what :func:`sandbox.load_scene` accepts. ``cloth-sandbox schema``
prints :func:`scene_schema`; ``python -m sandbox.schema_docs > docs/scenes.md``
regenerates the key reference, and a test fails when the file is stale.

Units are written in the fields' descriptions in brackets (``time step [s]``);
the reference lifts them into a column of their own.
"""

import inspect
import re

__all__ = ["scene_schema", "scene_reference", "SCHEMA_DIALECT"]

SCHEMA_DIALECT = "https://json-schema.org/draft/2020-12/schema"
_UNIT = re.compile(r"\[([A-Za-z0-9/^ .*-]+)\]")  # [m], [N s/m], [1/s^2]; not [:Class]


def scene_schema() -> dict:
    """The JSON Schema (draft 2020-12) of a scene file.

    Pydantic's schema, made friendlier for editors: the dialect and a title at
    the top, and the per-key titles pydantic derives from the key (``"Dt"``)
    dropped so an editor shows the description instead. Descriptions,
    defaults, ranges and the ``type`` discriminators are kept.
    """
    from .scene import Scene

    schema = Scene.model_json_schema()
    for model in [schema, *schema.get("$defs", {}).values()]:
        for key, prop in model.get("properties", {}).items():
            if prop.get("title") == key.replace("_", " ").title():
                del prop["title"]
    return {"$schema": SCHEMA_DIALECT, "title": "cloth-sandbox scene",
            **{k: v for k, v in schema.items() if k != "title"}}


# --------------------------------------------------------------------------- Markdown reference


def _anchor(name: str) -> str:
    return name.lower()


def _ref_name(node: dict) -> str | None:
    ref = node.get("$ref", "")
    return ref.rsplit("/", 1)[-1] if ref else None


def _yaml(value) -> str:
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return f"{value:g}"
    if isinstance(value, list):
        return "[" + ", ".join(_yaml(v) for v in value) + "]"
    if isinstance(value, dict):
        # (a key left at none is not written, as a scene file would leave it out)
        return "{" + ", ".join(f"{k}: {_yaml(v)}" for k, v in value.items() if v is not None) + "}"
    return str(value)


def _type(node: dict) -> str:
    """A short reading of a schema node: ``number``, ``[number, number, number]``, ``list of [Pin](#pin)``."""
    name = _ref_name(node)
    if name:
        return f"[{name}](#{_anchor(name)})"
    for key in ("oneOf", "anyOf"):
        if key in node:
            parts = [_type(n) for n in node[key] if n.get("type") != "null"]
            return " or ".join(dict.fromkeys(parts))
    if "const" in node:
        return f"`{node['const']}`"
    if "enum" in node:
        return "one of " + ", ".join(f"`{v}`" for v in node["enum"])
    kind = node.get("type")
    if kind == "array":
        if "prefixItems" in node:
            return "[" + ", ".join(_type(n) for n in node["prefixItems"]) + "]"
        return f"list of {_type(node.get('items', {}))}"
    return {"number": "number", "integer": "integer", "boolean": "true/false", "string": "text",
            "object": "mapping"}.get(kind, "any")


def _bounds(node: dict) -> str:
    low = (f"> {node['exclusiveMinimum']:g}" if "exclusiveMinimum" in node
           else f">= {node['minimum']:g}" if "minimum" in node else "")
    high = (f"< {node['exclusiveMaximum']:g}" if "exclusiveMaximum" in node
            else f"<= {node['maximum']:g}" if "maximum" in node else "")
    return " and ".join(p for p in (low, high) if p)


def _range(node: dict) -> str:
    for key in ("oneOf", "anyOf"):
        if key in node:
            return "; ".join(dict.fromkeys(r for r in (_range(n) for n in node[key]) if r))
    if node.get("type") == "array":
        items = node.get("prefixItems")
        each = dict.fromkeys(_bounds(n) for n in items) if items else {_bounds(node.get("items", {})): None}
        each_text = f"each {next(iter(each))}" if len(each) == 1 and next(iter(each)) else ""
        count = f"at least {node['minItems']} item(s)" if "minItems" in node and not items else ""
        return ", ".join(p for p in (count, each_text) if p)
    return _bounds(node)


def _default(prop: dict, required: bool) -> str:
    if required:
        return "required"
    if "default" not in prop:
        return "`[]`" if prop.get("type") == "array" else ""
    text = _yaml(prop["default"])
    if prop["default"] is None:
        return "none"
    return f"`{text}`" if len(text) <= 48 else "see below"


def _cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def _models_in_order(schema: dict) -> list[tuple[str, dict]]:
    """The scene and every model it refers to, depth-first in key order."""
    defs, seen, out = schema.get("$defs", {}), set(), []

    def refs(node):
        if isinstance(node, dict):
            name = _ref_name(node)
            if name:
                yield name
            for value in node.values():
                yield from refs(value)
        elif isinstance(node, list):
            for value in node:
                yield from refs(value)

    def visit(name, model):
        if name in seen:
            return
        seen.add(name)
        out.append((name, model))
        for prop in model.get("properties", {}).values():
            for ref in refs(prop):
                visit(ref, defs[ref])

    visit("Scene", schema)
    return out


def _doc_text(text: str) -> str:
    text = re.sub(r":\w+:`([^`]+)`", r"`\1`", text.strip())  # Sphinx roles such as :mod:`sandbox.wind`
    return re.sub(r"``([^`]+)``", r"`\1`", text)


def scene_reference() -> str:
    """The Markdown key reference of scene files, as in ``docs/scenes.md``."""
    schema = scene_schema()
    lines = [
        "# Scene file reference",
        "",
        "<!-- Generated from the schema by `python -m sandbox.schema_docs > docs/scenes.md`; do not edit. -->",
        "",
        "Every key a scene file accepts, with its unit, default and allowed range. Units are SI;",
        "a key marked *required* has no default. Unknown keys are errors, numbers must be finite",
        "(no `.nan`, `.inf`), and text is never read as a number (`\"0.01\"` is an error).",
        "`cloth-sandbox validate FILE` checks a file; `cloth-sandbox schema` prints this schema as",
        "JSON Schema (draft 2020-12) for editor completion, e.g. with the YAML language server:",
        "`# yaml-language-server: $schema=scene.schema.json` at the top of a scene.",
        "",
    ]
    for name, model in _models_in_order(schema):
        lines += _section("Scene (the top level)" if name == "Scene" else name, model)
    return "\n".join(lines + _constraint_sections() + _limits_section())


def _section(title: str, model: dict) -> list[str]:
    """A model's heading, description and key table."""
    lines = [f"## {title}", ""]
    if model.get("description"):
        lines += [_doc_text(model["description"]), ""]
    extra = model.get("additionalProperties")
    if extra is True:
        lines += ["Keys other than these are passed to the plugin as parameters.", ""]
    lines += ["| key | type | unit | default | range | description |",
              "|---|---|---|---|---|---|"]
    required = set(model.get("required", []))
    for key, prop in model.get("properties", {}).items():
        description = prop.get("description", "")
        if not description and "const" in prop:
            description = "selects this kind"
        unit = " or ".join(dict.fromkeys(_UNIT.findall(description))) or "–"
        lines.append("| " + " | ".join(_cell(c) for c in (
            f"`{key}`", _type(prop), unit, _default(prop, key in required), _range(prop) or "–",
            _doc_text(description))) + " |")
    return lines + [""]


def _constraint_sections() -> list[str]:
    """The keys of each built-in constraint that declares a ``params_model`` (resolved through the registry)."""
    from .registry import CONSTRAINTS

    lines = []
    for name in CONSTRAINTS.names():
        if CONSTRAINTS.origin(name) != "built-in":
            continue
        cls = CONSTRAINTS.get(name)
        if cls.params_model is None:
            continue
        model = cls.params_model.model_json_schema()
        # the class's first line, then the parameters' docstring past its own first line
        more = inspect.cleandoc(cls.params_model.__doc__ or "").partition("\n")[2].strip()
        model["description"] = "\n\n".join(p for p in (
            f"`{{type: {name}, ...}}` in `constraints`: {cls.describe().rstrip('.')}; relaxation "
            f"{' or '.join(cls.methods)}.", more) if p)
        lines += _section(f"Constraint `{name}`", model)
    return lines


def _limits_section() -> list[str]:
    """The resource limits (:mod:`sandbox.limits`), which bound what any scene may ask for."""
    import dataclasses

    from .limits import LIMITS, format_bytes

    lines = ["## Limits", "",
             "What a scene may ask of the machine is bounded, and checked before anything is allocated:",
             "a scene over a limit is an error with its file, line and key, like any other mistake. With",
             "`--precision f32` (the default) every number must also fit a 32-bit float. Raise a limit",
             "with `--limit NAME=VALUE` (`view`, `render` and `validate`; sizes take K, M, G or T), or",
             "in Python with `load_scene(..., limits=dataclasses.replace(sandbox.limits.LIMITS, NAME=VALUE))`.",
             "", "| limit | default | what it bounds |", "|---|---|---|"]
    for f in dataclasses.fields(LIMITS):
        value = getattr(LIMITS, f.name)
        shown = ("available memory" if value is None
                 else format_bytes(value) if f.name == "scene_bytes" else f"{value:,}".replace(",", " "))
        lines.append(f"| `{f.name}` | {shown} | {_cell(f.metadata['doc'])} |")
    return lines + [""]


if __name__ == "__main__":
    print(scene_reference(), end="")
