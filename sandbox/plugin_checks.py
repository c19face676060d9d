"""What the plugin resolver checks, and errors that point at the plugin.

- :func:`contract_problems`: what a plugin class lacks before anything runs (a step, a
  relaxation pass, a declared order), each naming the item of the contract in
  ``docs/plugins.md`` it breaks;
- :func:`guarded_import`: runs a plugin's import with ``ti.init`` / ``ti.reset`` refused
  (cloth-sandbox initialises Taichi once; a plugin re-initialising it at import, as
  Taichi's own examples do, would free every field of the running simulation) and with
  ``sys.exit`` caught;
- :func:`plugin_location`: the plugin's own file and line in an exception, from the
  Python traceback or from the text of a Taichi compile error (whose frames are
  Taichi's, the plugin's ``ti.func`` being compiled as part of the simulation's kernel).
"""

from __future__ import annotations

import contextlib
import inspect
import re
import traceback
import sys
from pathlib import Path

__all__ = ["PluginError", "PluginFault", "contract_problems", "guarded_import", "plugin_location", "describe_failure",
           "GUIDE"]


class PluginError(LookupError):
    """A plugin that cannot be found or loaded (raised by the resolver, :mod:`sandbox.plugins`)."""


#: where the contracts are stated, for messages
GUIDE = "docs/plugins.md"

_CORE = Path(__file__).resolve().parent          # sandbox/
_BUILTIN = (_CORE.parent / "integrators", _CORE.parent / "constraints")
_TAICHI_FILE = re.compile(r'File "([^"]+)", line (\d+), in (\w+):')


class _TaichiInitCalled(RuntimeError):
    pass


class PluginFault(PluginError):
    """Raised where a plugin was found but broke its contract or failed (exit code 5).

    Attributes:
        file, line: where in the plugin (``None`` when not known).
    """

    def __init__(self, message: str, file: str | None = None, line: int | None = None):
        super().__init__(message)
        self.file, self.line = file, line


_STDLIB = Path(contextlib.__file__).resolve().parent


def _plugin_files() -> set[Path]:
    """The source files of every Integrator and Constraint subclass defined so far."""
    from .constraint import Constraint
    from .integrator import Integrator

    files, todo = set(), [Integrator, Constraint]
    while todo:
        cls = todo.pop()
        todo += cls.__subclasses__()
        module = sys.modules.get(cls.__module__)
        if getattr(module, "__file__", None):
            files.add(Path(module.__file__).resolve())
    return files


def _is_core(filename: str) -> bool:
    """Not a plugin's code: cloth-sandbox, its built-ins, the standard library, or an installed package
    that defines no plugin (numpy, Taichi)."""
    try:
        path = Path(filename).resolve()
    except (OSError, ValueError):
        return True
    if path.suffix != ".py" or path.is_relative_to(_CORE) or any(path.is_relative_to(b) for b in _BUILTIN):
        return True
    if "site-packages" in path.parts or "dist-packages" in path.parts or path.is_relative_to(_STDLIB):
        return path not in _plugin_files()
    return False


def plugin_location(exc: BaseException, files: tuple[str, ...] = (), anywhere: bool = False
                    ) -> tuple[str, int] | None:
    """``(file, line)`` of the innermost frame of plugin code in ``exc`` (or its causes), or None.

    Plugin code is ``files`` if given, else the files of the modules that define an Integrator or
    Constraint subclass (not cloth-sandbox's own); with ``anywhere``, any Python file outside
    cloth-sandbox, its built-ins, the standard library and installed packages (a module being
    imported has defined no class yet). A Taichi compile error's frames are Taichi's own, so its
    message (``File "...", line N, in f:`` blocks) is read as well.
    """
    wanted = {Path(f).resolve() for f in files}
    if not wanted and not anywhere:
        wanted = {f for f in _plugin_files() if not _is_core(str(f))}

    def ours(filename: str) -> bool:
        try:
            path = Path(filename).resolve()
        except (OSError, ValueError):
            return False
        return path in wanted if wanted or not anywhere else not _is_core(filename)

    while exc is not None:
        found = None
        for filename, line, _ in _TAICHI_FILE.findall(str(exc)):
            if ours(filename):
                found = (str(Path(filename).resolve()), int(line))
        if found is None and isinstance(exc, SyntaxError) and exc.filename and ours(exc.filename):
            found = (str(Path(exc.filename).resolve()), int(exc.lineno or 0))
        if found is None:
            for frame, line in traceback.walk_tb(exc.__traceback__):
                if ours(frame.f_code.co_filename):
                    found = (str(Path(frame.f_code.co_filename).resolve()), line)
        if found is not None:
            return found
        exc = exc.__cause__ or exc.__context__
    return None


def _reason(exc: BaseException) -> str:
    if isinstance(exc, _TaichiInitCalled):
        return str(exc)
    if isinstance(exc, SystemExit):
        return (f"it called sys.exit({exc.code!r}); a plugin never ends the process: raise an exception "
                f"instead ({GUIDE}, rule P3)")
    text = str(exc).strip()
    if isinstance(exc, PluginError):  # raised by cloth-sandbox itself (a name clash): its message says it all
        return text
    if type(exc).__name__.startswith("Taichi"):
        last = [ln for ln in text.splitlines() if ln.strip()]
        text = (last[-1].strip() if last else text) + (
            f" (Taichi could not compile the plugin's code into the simulation's kernel; "
            f"{GUIDE}, 'Taichi scope')")
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def describe_failure(exc: BaseException, what: str, files: tuple[str, ...] = ()) -> PluginFault | None:
    """A :class:`PluginFault` saying where ``exc`` was raised in a plugin, or None if not in one.

    Args:
        what: the plugin and the moment, e.g. ``"integrator 'kdk' failed in its step"``.
    """
    where = plugin_location(exc, files)
    if where is None:
        return None
    return PluginFault(f"{what}: {where[0]}:{where[1]}: {_reason(exc)}", *where)


def _refuse_init(*args, **kwargs):
    raise _TaichiInitCalled(f"it calls ti.init() or ti.reset() while being imported; cloth-sandbox "
                            f"initialises Taichi once, and re-initialising frees every field of the running "
                            f"simulation: remove the call, or keep it under if __name__ == '__main__' "
                            f"({GUIDE}, rule P2)")


@contextlib.contextmanager
def guarded_import(what: str, files: tuple[str, ...] = ()):
    """Run a plugin's import: ``ti.init``/``ti.reset`` refused, any failure (``sys.exit``
    included) a :class:`PluginFault` naming the plugin's file and line."""
    import taichi as ti

    saved = ti.init, ti.reset
    ti.init = ti.reset = _refuse_init
    try:
        yield
    except (Exception, SystemExit) as exc:
        where = plugin_location(exc, files, anywhere=True) or ((files[0], 0) if files else None)
        at = f"{where[0]}:{where[1]}: " if where else ""
        raise PluginFault(f"{what}: {at}{_reason(exc)}", *(where or (None, None))) from exc
    finally:
        ti.init, ti.reset = saved


def _where(cls) -> str:
    try:
        return f"{inspect.getsourcefile(cls)}:{inspect.getsourcelines(cls)[1]}"
    except (OSError, TypeError):
        return f"{cls.__module__}.{cls.__qualname__}"


def _overrides(cls, base, name: str) -> bool:
    return getattr(cls, name) is not getattr(base, name)


def contract_problems(cls) -> list[str]:
    """What ``cls`` (an Integrator or Constraint subclass) lacks, each with its contract item."""
    from .constraint import Constraint
    from .integrator import ExplicitRK, Integrator

    problems = []
    if issubclass(cls, Integrator):
        if not (_overrides(cls, Integrator, "plan") or _overrides(cls, Integrator, "step")):
            problems.append("defines neither plan() nor step(): one of them describes a step (integrator "
                            "contract I4)")
        if issubclass(cls, ExplicitRK) and not hasattr(cls, "tableau"):
            problems.append("is an ExplicitRK without a 'tableau' class attribute (integrator contract I4)")
        for attr in ("order", "evaluations"):
            value = getattr(cls, attr, None)
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                problems.append(f"'{attr}' must be a whole number, found {value!r} (integrator contract I2)")
    elif issubclass(cls, Constraint):
        if cls.fused and not _overrides(cls, Constraint, "relax"):
            problems.append("sets fused = True but defines no ti.func relax(dt) (constraint contract C5)")
        if not cls.fused and not (_overrides(cls, Constraint, "project") or _overrides(cls, Constraint, "relax")):
            problems.append("defines neither a ti.func relax(dt) (with fused = True) nor project(system, dt) "
                            "(constraint contract C5)")
        if not cls.fused and _overrides(cls, Constraint, "relax") and not _overrides(cls, Constraint, "project"):
            problems.append("defines a ti.func relax(dt) but not fused = True, so it would never run "
                            "(constraint contract C5)")
        unknown = [m for m in cls.methods if m not in ("gauss_seidel", "jacobi")]
        if unknown or not cls.methods:
            problems.append(f"'methods' must name gauss_seidel and/or jacobi, found {cls.methods!r} "
                            "(constraint contract C3)")
    return [f"{cls.__name__} ({_where(cls)}) {p}" for p in problems]
