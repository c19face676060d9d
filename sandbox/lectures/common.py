"""What the lecture tools share: the integrator list, one simulation per integrator."""

from __future__ import annotations

from ..viewer.video import OutputError

__all__ = ["integrator_names", "DEFAULT_COMPARISON", "require", "MissingExtra"]

#: the lecture's four: the one that explodes, the two that stay bounded, the accurate one
DEFAULT_COMPARISON = ("explicit_euler", "symplectic_euler", "rk4", "verlet")


def integrator_names(text: str | None, default=None) -> list[str]:
    """The integrators of ``--integrators a,b,c``, each resolved through the registry.

    Args:
        text: comma-separated ids, ``module:Class`` or ``./file.py:Class``; None: ``default``
            (None: every registered integrator).

    Raises:
        PluginError: for a name the registry does not know (with its did-you-mean).
        ValueError: for an empty item or a name given twice.
    """
    from ..registry import INTEGRATORS

    if text is None:
        return list(default) if default is not None else INTEGRATORS.names()
    names = [part.strip() for part in text.split(",")]
    if any(not name for name in names):
        raise ValueError(f"--integrators '{text}': expected comma-separated integrator ids such as "
                         "explicit_euler,symplectic_euler,rk4 (an item is empty)")
    twice = sorted({name for name in names if names.count(name) > 1})
    if twice:
        raise ValueError(f"--integrators '{text}': {', '.join(twice)} given more than once")
    for name in names:
        INTEGRATORS.get(name)  # unknown: a PluginError naming the known ones
    return names


def require(module: str, extra: str, what: str):
    """Import an optional dependency, or raise :class:`MissingExtra` naming the extra that installs it."""
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError:
        raise MissingExtra(f"{what} needs the optional package '{module}': pip install "
                           f"'cloth-sandbox[{extra}]'") from None


class MissingExtra(OutputError):
    """An optional extra (``plots``, ``usd``, ``ray``) is not installed; the command exits 4."""
