"""Keeps docs/plugins.md's copies in step with their sources: ``python -m sandbox.plugin_docs``.

The guide states the contracts once — they are the docstrings of :class:`~sandbox.Integrator`
and :class:`~sandbox.Constraint` — and shows the stable attributes of
:class:`~sandbox.ParticleSystem` and the example files verbatim. Each copy sits between
``<!-- generated: WHAT -->`` and ``<!-- end -->``; this module rewrites them (``--check``
only says whether they are stale; a test runs it).
"""

import inspect
import re
import sys
from pathlib import Path

__all__ = ["render", "GUIDE"]

ROOT = Path(__file__).resolve().parent.parent
GUIDE = ROOT / "docs" / "plugins.md"
_BLOCK = re.compile(r"(<!-- generated: (?P<what>[^>]+?) -->\n)(?P<body>.*?)(<!-- end -->)", re.DOTALL)


def _markdown(text: str) -> str:
    """reST as the guide writes it: ``x`` -> `x`, :class:`~a.B` -> `B`."""
    text = re.sub(r":(?:class|meth|func|mod):`~?([^`]+)`", lambda m: "`" + m.group(1).split(".")[-1] + "`", text)
    return text.replace("``", "`")


def _contract(cls, title: str, letter: str) -> str:
    doc = inspect.cleandoc(cls.__doc__)
    items = doc.split("The contract for implementers:")[1].split("Attributes:")[0].strip()
    count = len(re.findall(r"^\d+\. ", items, flags=re.MULTILINE))
    return (f"## The {title} contract ({letter}1–{letter}{count})\n\nThis is the docstring of "
            f"`sandbox.{cls.__name__}`, copied by `python -m sandbox.plugin_docs`:\n\n" + _markdown(items) + "\n")


def _attributes() -> str:
    from .system import ParticleSystem

    doc = inspect.cleandoc(ParticleSystem.__doc__)
    stable = inspect.cleandoc(doc.split("Stable attributes (plugin API):")[1].split("Args:")[0])
    return "```text\n" + _markdown(stable) + "\n```\n"


def _file(path: str) -> str:
    fence = "toml" if path.endswith(".toml") else "yaml" if path.endswith(".yaml") else "python"
    return f"```{fence}\n{(ROOT / path).read_text()}```\n"


def _generated(what: str) -> str:
    from .constraint import Constraint
    from .integrator import Integrator

    if what == "integrator contract":
        return _contract(Integrator, "integrator", "I")
    if what == "constraint contract":
        return _contract(Constraint, "constraint", "C")
    if what == "system attributes":
        return _attributes()
    if what.startswith("file "):
        return _file(what[len("file "):])
    raise ValueError(f"docs/plugins.md: unknown generated block '{what}'")


def render(text: str) -> str:
    """``text`` with every generated block rewritten from its source."""
    return _BLOCK.sub(lambda m: m.group(1) + _generated(m.group("what")) + m.group(4), text)


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    text = GUIDE.read_text()
    fresh = render(text)
    if "--check" in argv:
        print("docs/plugins.md is up to date" if fresh == text else
              "docs/plugins.md is stale: run python -m sandbox.plugin_docs")
        return 0 if fresh == text else 1
    GUIDE.write_text(fresh)
    return 0


if __name__ == "__main__":
    sys.exit(main())
