"""Plugin registries: one resolver for integrators and constraints.

A plugin is found by id (``"rk4"``), import path (``"my_pkg.rk:Ralston"``),
file (``"./ralston.py:Ralston"`` or ``"./ralston.py"``) or class. Built-ins are
listed as lazy ``"module:Class"`` strings and loaded through the same path as a
user's plugin, so the core never imports them. Installed packages add
plugins through an entry-point group; a broken one is reported as a warning
and kept out of the list, never a crash at start-up.
"""

from __future__ import annotations

import difflib
import importlib
import importlib.util
import sys
import warnings
from dataclasses import dataclass
from importlib.metadata import entry_points
from pathlib import Path

from .plugin_checks import PluginError, PluginFault, contract_problems, guarded_import

__all__ = ["Registry", "PluginError", "PluginInfo", "FILE_MODULE_PREFIX"]

#: a plugin file is imported as the module ``FILE_MODULE_PREFIX + <hash of its absolute path>``
FILE_MODULE_PREFIX = "cloth_sandbox_plugin_"
#: "file <path>" while a plugin file runs: the origin of what it registers, in either registry
_loading_origin: str | None = None


@dataclass(frozen=True)
class PluginInfo:
    name: str
    origin: str        # "built-in", "entry point (dist)", "file: path", "registered"
    target: str        # "module:Class" or a file path
    description: str = ""


def _resolved_from(path: str) -> str:
    """How a relative plugin path was resolved, for 'not found' messages."""
    if Path(path).expanduser().is_absolute():
        return ""
    return f" ('{path}' is resolved against the working folder {Path.cwd()}; in a scene file, against the scene's folder)"


def _same_class(held: str, target: str) -> bool:
    """Whether ``module:Class`` strings name one class: equal, or a class of a package re-exported by it
    (an entry point ``my_pkg:Ralston`` for ``my_pkg.ralston:Ralston``)."""
    if held == target:
        return True
    (held_module, _, held_class), (module, _, cls) = held.partition(":"), target.partition(":")
    return held_class == cls and module.startswith(held_module + ".")


def _first_line(cls) -> str:
    return (cls.__doc__ or "").strip().splitlines()[0] if cls.__doc__ else ""


class Registry:
    """Maps plugin ids to classes; see the module docstring for what it resolves."""

    def __init__(self, kind: str, base: type | None, builtins: dict[str, str], group: str,
                 moved: dict[str, str] | None = None):
        self.kind, self.base, self.group = kind, base, group
        #: names that are no longer plugins of this kind -> what to write instead (said when one is asked for)
        self.moved = dict(moved or {})
        self._lazy: dict[str, tuple[str, str]] = {n: (t, "built-in") for n, t in builtins.items()}
        self._classes: dict[str, type] = {}
        self._origins: dict[str, str] = {}
        self._targets: dict[str, str] = {}      # name -> "module:Class" of the loaded class
        self._replaced: dict[str, str] = {}     # name -> what a replace=True registration replaced
        self._scanned_entry_points = False
        self._shadowed: list[str] = []          # entry points that clash with a built-in's name
        self._checked: set[type] = set()        # classes that passed the contract checks

    # -- registration -------------------------------------------------------------

    def register(self, name: str, *, replace: bool = False):
        """Class decorator: ``@register_integrator("ralston")``.

        A name held by a built-in, an installed entry point or another plugin is refused with a
        :class:`PluginError` naming both, unless ``replace=True`` (then ``plugins`` reports what was
        replaced). The same class registering again (a file reloaded) is not a clash.
        """
        if not name or not name.replace("_", "").replace("-", "").isalnum():
            raise ValueError(f"{self.kind} id '{name}' must be letters, digits, '_' or '-'")
        caller = sys._getframe(1)
        where = f"{caller.f_code.co_filename}:{caller.f_lineno}"

        def decorate(cls):
            if self.base is not None and not (isinstance(cls, type) and issubclass(cls, self.base)):
                raise TypeError(f"{cls!r} is not a subclass of {self.base.__name__}")
            self._scan_entry_points()
            target = f"{cls.__module__}:{cls.__qualname__}"
            origin = _loading_origin or f"registered in {cls.__module__}"
            held = self._holder(name)
            lazy = name in self._lazy and _same_class(self._lazy[name][0], target)
            if held is not None and not _same_class(held[0], target):
                if name in self._replaced and lazy:
                    return cls  # the built-in a plugin replaced is imported after all: the plugin keeps the name
                if not replace:
                    shown = cls.__qualname__ if cls.__module__.startswith(FILE_MODULE_PREFIX) else target
                    raise PluginError(
                        f"{self.kind} name '{name}' is taken: {held[1]} ({held[0]}) has it, and {origin} "
                        f"({shown}, {where}) registers it again; choose another name, or write "
                        f"register_{self.kind}('{name}', replace=True) to replace it")
                self._replaced[name] = f"{held[1]} {held[0]}"
                origin = f"{origin}, replacing {held[1]} {held[0]}"
            elif lazy:
                origin = self._lazy[name][1]
            cls.name = name
            self._classes[name] = cls
            self._origins[name] = origin
            self._targets[name] = target
            return cls

        return decorate

    def _holder(self, name: str) -> tuple[str, str] | None:
        """``(target, origin)`` of what holds ``name`` now (a loaded class or a lazy entry), or None."""
        if name in self._classes:
            return self._targets[name], self._origins[name]
        return self._lazy.get(name)

    def snapshot(self) -> tuple:
        """The registrations as they stand, for :meth:`restore` (tests that register plugins)."""
        return (dict(self._lazy), dict(self._classes), dict(self._origins), dict(self._targets),
                dict(self._replaced), self._scanned_entry_points, list(self._shadowed))

    def restore(self, state: tuple) -> None:
        """Back to a :meth:`snapshot`: what was registered since is forgotten."""
        lazy, classes, origins, targets, replaced, scanned, shadowed = state
        self._lazy, self._classes, self._origins, self._targets = dict(lazy), dict(classes), dict(origins), dict(targets)
        self._replaced, self._scanned_entry_points, self._shadowed = dict(replaced), scanned, list(shadowed)

    def _scan_entry_points(self):
        if self._scanned_entry_points:
            return
        self._scanned_entry_points = True
        for ep in entry_points(group=self.group):
            dist = getattr(ep, "dist", None)
            origin = f"entry point ({dist.name if dist else 'installed'})"
            if ep.name in self._lazy:
                if self._lazy[ep.name][0] != ep.value:
                    self._shadowed.append(f"{self.kind} '{ep.name}' of the {origin} ({ep.value}) is ignored: "
                                          f"the {self._lazy[ep.name][1]} {self._lazy[ep.name][0]} has that name")
                continue
            self._lazy[ep.name] = (ep.value, origin)

    # -- lookup ---------------------------------------------------------------------

    def names(self) -> list[str]:
        """Every id that can be resolved (built-in, installed and registered)."""
        self._scan_entry_points()
        return sorted(set(self._lazy) | set(self._classes))

    def infos(self) -> list[PluginInfo]:
        """One entry per plugin; broken installed plugins are warned about and skipped."""
        out = []
        self._scan_entry_points()
        for message in self._shadowed:
            warnings.warn(message, RuntimeWarning, stacklevel=2)
        for name in self.names():
            try:
                cls = self.get(name)
            except PluginError as exc:
                warnings.warn(str(exc), RuntimeWarning, stacklevel=2)
                continue
            target = self._targets.get(name) or self._lazy.get(name, (f"{cls.__module__}:{cls.__qualname__}",))[0]
            out.append(PluginInfo(name, self._origins.get(name, "registered"), target, _first_line(cls)))
        return out

    def origin(self, name: str) -> str:
        return self._origins.get(name, self._lazy.get(name, ("", "registered"))[1])

    def get(self, spec):
        """Resolve ``spec`` (id, ``module:Class``, file path, or class) to a class."""
        if isinstance(spec, type):
            if self.base is not None and not issubclass(spec, self.base):
                raise PluginError(f"{spec!r} is not a subclass of {self.base.__name__}")
            if spec not in self._checked:

                problems = contract_problems(spec)
                if problems:
                    raise PluginFault(f"{self.kind} plugin " + "; ".join(problems))
                self._checked.add(spec)
            return spec
        if not isinstance(spec, str) or not spec:
            raise PluginError(f"a {self.kind} is given by a name, found {spec!r}")
        if spec in self._classes:
            return self._classes[spec]
        self._scan_entry_points()
        if spec in self._lazy:
            target, origin = self._lazy[spec]
            cls = self._import(target, origin)
            if spec not in self._classes:  # a lazy target that does not register itself
                self._classes[spec], self._origins[spec], self._targets[spec] = cls, origin, target
            return self._classes[spec]
        path, _, attr = spec.rpartition(":") if ":" in spec else (spec, "", "")
        if path.endswith(".py") or "/" in path or spec.endswith(".py"):
            return self._load_file(path or spec, attr)
        if ":" in spec:
            return self._import(spec, "import path")
        known = self.names()
        if spec in self.moved:
            raise PluginError(f"'{spec}' is not a {self.kind} any more: {self.moved[spec]}. Available: {', '.join(known)}")
        close = difflib.get_close_matches(spec, known, n=1)
        hint = f"; did you mean '{close[0]}'?" if close else "."
        raise PluginError(f"unknown {self.kind} '{spec}'{hint} Available: {', '.join(known)}")

    def _import(self, target: str, origin: str):

        module_name, _, attr = target.partition(":")
        try:
            with guarded_import(f"cannot load {self.kind} '{target}' ({origin})"):
                module = importlib.import_module(module_name)
        except PluginFault as exc:
            missing = exc.__cause__
            if isinstance(missing, ModuleNotFoundError) and missing.name and module_name.startswith(missing.name):
                raise PluginError(f"{self.kind} '{target}' ({origin}): no module named '{missing.name}' on the "
                                  f"Python path (sys.path; the working folder is {Path.cwd()})") from None
            raise
        cls = getattr(module, attr, None) if attr else None
        if cls is None or not isinstance(cls, type):
            raise PluginError(f"'{target}' ({origin}) does not name a class"
                              + (f" (the module {getattr(module, '__file__', module_name)} has no '{attr}')"
                                 if attr and cls is None else ""))
        return self.get(cls)

    def reload_file(self, path: str) -> None:
        """Execute the plugin file at ``path`` again: what it registers replaces its old classes (the
        viewer's hot reload). On an error the module that worked stays, and a :class:`PluginError` says why."""
        self._load_file(path, "", reload=True, pick=False)

    def _load_file(self, path: str, attr: str, reload: bool = False, pick: bool = True):
        global _loading_origin

        file = Path(path).expanduser().absolute()
        if not file.exists():
            raise PluginError(f"{self.kind} plugin file not found: {file}" + _resolved_from(path))
        if file.is_dir():
            raise PluginError(f"{self.kind} plugin {file} is a folder, not a .py file: name a file in it "
                              f"('{file}/name.py[:Class]'), or a package on the Python path as 'package.module:Class'")
        if file.suffix != ".py":
            raise PluginError(f"{self.kind} plugin {file} is not a Python file: a plugin file's name ends in .py "
                              f"(or name an installed plugin by its id or 'package.module:Class')")
        file = file.resolve()
        module_name = f"{FILE_MODULE_PREFIX}{abs(hash(str(file)))}"
        module = None if reload else sys.modules.get(module_name)
        before = dict(self._classes)
        if module is None:
            spec = importlib.util.spec_from_file_location(module_name, file)
            module = importlib.util.module_from_spec(spec)
            previous = sys.modules.get(module_name)
            sys.modules[module_name] = module
            _loading_origin = f"file {file}"
            try:
                with guarded_import(f"cannot load {self.kind} plugin {file}", (str(file),)):
                    spec.loader.exec_module(module)
            except PluginError:
                if previous is None:
                    del sys.modules[module_name]
                else:  # a failed reload keeps the module that worked
                    sys.modules[module_name] = previous
                raise
            finally:
                _loading_origin = None
        if not pick:
            return module
        if attr:
            cls = getattr(module, attr, None)
            if not isinstance(cls, type):
                raise PluginError(f"{file} has no class '{attr}'")
            return self.get(cls)
        found = [c for c in vars(module).values()
                 if isinstance(c, type) and c.__module__ == module_name
                 and (self.base is None or issubclass(c, self.base))]
        new = [c for n, c in self._classes.items() if before.get(n) is not c and c in found]
        candidates = new or found
        if len(candidates) != 1:
            names = ", ".join(c.__name__ for c in candidates) or "none"
            raise PluginError(f"{file} defines {len(candidates)} {self.kind} classes ({names}); "
                              f"name one as '{path}:ClassName'")
        return self.get(candidates[0])
