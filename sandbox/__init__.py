"""cloth-sandbox: mass-spring cloth in Taichi with plugin integrators and constraints.

This module is the one import path for users and plugin authors. Its names are loaded on
first use, so ``import sandbox`` (and the command line's start-up, where Ctrl-C must not
give a traceback) does not import Taichi until something needs it.
"""

import importlib
import os

# Taichi prints a banner on stdout when imported, ahead of the CLI's own output (the JSON of
# 'cloth-sandbox schema'); ENABLE_TAICHI_HEADER_PRINT=1 brings it back.
os.environ.setdefault("ENABLE_TAICHI_HEADER_PRINT", "False")

#: each public name and the module that defines it
_EXPORTS = {
    "Simulation": "simulation", "Diverged": "simulation",
    "Scene": "scene", "SceneError": "scene", "SceneIssue": "scene", "load_scene": "scene",
    "init": "runtime", "BackendError": "runtime",
    "Integrator": "integrator", "ExplicitRK": "integrator", "ButcherTableau": "integrator",
    "Evaluate": "integrator", "Differential": "integrator", "Update": "integrator", "Once": "integrator",
    "StepHistory": "integrator",
    "Constraint": "constraint", "ForceTerm": "forces", "ParticleSystem": "system",
    "register_integrator": "registry", "register_constraint": "registry", "integrators": "registry",
    "constraints": "registry", "integrator_class": "registry", "constraint_class": "registry",
    "integrator_plugins": "registry", "constraint_plugins": "registry",
    "PluginError": "plugins", "PluginInfo": "plugins", "Registry": "plugins",
}

__all__ = list(_EXPORTS)

__version__ = "0.1.0"


def __getattr__(name: str):
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'sandbox' has no attribute '{name}'")
    value = getattr(importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(_EXPORTS))
