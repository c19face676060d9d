"""Hot reload: plugin files read again from disk and the integrator re-selected, the cloth's state kept.

The viewer's ``u`` key and its panel button call :func:`reload_plugins`; its integrator switch
(``i``) goes through :func:`switch_integrator` too. Either way a plugin that fails — to load, to
compile, in its first step — leaves the previous integrator running and the state as it was, and
the failure is a message naming the plugin's file and line. Constraints are not re-created:
a constraint file's new code takes effect in the next simulation.
"""

import sys
from pathlib import Path

__all__ = ["switch_integrator", "reload_plugins", "plugin_files"]


def plugin_files() -> list[Path]:
    """The plugin files loaded so far (what a reload reads again)."""
    from .plugins import FILE_MODULE_PREFIX

    return sorted({Path(m.__file__) for name, m in list(sys.modules.items())
                   if name.startswith(FILE_MODULE_PREFIX) and getattr(m, "__file__", None)})


def switch_integrator(sim, spec) -> None:
    """``sim.set_integrator(spec)``, tried on one step first: on any failure the previous integrator
    is put back, the state is as it was, and the error is raised as a PluginError naming the plugin."""
    from .plugin_checks import PluginFault, describe_failure
    from .plugins import PluginError

    system = sim.system
    # the previous integrator with its compiled step, put back as it was: compiling it again would read
    # its ti.funcs' source from the file, which may now hold the broken edit
    previous = sim._integrator_state()
    x, v, time, steps = sim.positions(), sim.velocities(), sim.time, sim.steps

    def restore():
        system.x.from_numpy(system.to_float(x))
        system.v.from_numpy(system.to_float(v))
        system.time, sim.steps = time, steps

    try:
        sim.set_integrator(spec)
        sim.step(1)  # compiles the new step and runs it once
    except (Exception, SystemExit) as exc:  # noqa: BLE001 -- whatever the plugin did, the old one runs on
        restore()
        sim._put_back(previous)
        sim.diverged = None
        if isinstance(exc, PluginError):
            raise
        fault = describe_failure(exc, f"integrator '{getattr(spec, 'name', spec)}' failed in its first step")
        raise (fault or PluginFault(f"integrator '{spec}' failed in its first step: "
                                    f"{type(exc).__name__}: {exc}")) from exc
    restore()
    sim.integrator.reset()


def reload_plugins(sim) -> str:
    """Read every loaded plugin file again and re-select the integrator from its new code.

    Returns what was done, for the viewer's message; raises a PluginError (the previous code
    keeps running) when a file cannot be loaded or the new integrator fails.
    """
    from .plugins import FILE_MODULE_PREFIX
    from .registry import INTEGRATORS

    files = plugin_files()
    if not files:
        return "no plugin files to reload (name one with --integrator ./file.py or in the scene)"
    current = type(sim.integrator)
    params = dict(sim.scene.integrator.params) if _scene_class(sim) is current else {}
    for file in files:
        INTEGRATORS.reload_file(str(file))  # (a file registers into both registries as it runs)
    done = f"reloaded {', '.join(f.name for f in files)}"
    if not current.__module__.startswith(FILE_MODULE_PREFIX):
        return done + f"; the integrator '{sim.integrator_name}' is not from a file and stays"
    module = sys.modules[current.__module__]
    new = getattr(module, current.__qualname__, None)
    if new is None:
        raise _missing(current, module)
    switch_integrator(sim, new(**params))
    return done + f"; integrator '{sim.integrator_name}' runs its new code (state kept)"


def _scene_class(sim):
    from .plugins import PluginError
    from .registry import INTEGRATORS

    try:
        return INTEGRATORS.get(sim.scene.integrator.name)
    except PluginError:
        return None


def _missing(cls, module):
    from .plugin_checks import PluginFault

    return PluginFault(f"{module.__file__} no longer defines {cls.__qualname__}; the old code keeps running")
