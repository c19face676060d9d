"""cloth-sandbox: mass-spring cloth in Taichi with plugin integrators and constraints.

This module is the one import path for users and plugin authors.
"""

import os

# Taichi prints a banner on stdout when imported, ahead of the CLI's own output (the JSON of
# 'cloth-sandbox schema'); ENABLE_TAICHI_HEADER_PRINT=1 brings it back.
os.environ.setdefault("ENABLE_TAICHI_HEADER_PRINT", "False")

from .constraint import Constraint
from .integrator import ButcherTableau, Evaluate, ExplicitRK, Integrator, Once, Update
from .plugins import PluginError, PluginInfo, Registry
from .runtime import BackendError, init
from .scene import Scene, SceneError, SceneIssue, load_scene
from .system import ForceTerm, ParticleSystem

__all__ = [
    "Simulation", "Diverged", "Scene", "SceneError", "SceneIssue", "load_scene", "init",
    "Integrator", "ExplicitRK", "ButcherTableau", "Evaluate", "Update", "Once", "Constraint", "ForceTerm", "ParticleSystem",
    "register_integrator", "register_constraint", "integrators", "constraints",
    "integrator_class", "constraint_class", "integrator_plugins", "constraint_plugins",
    "PluginError", "PluginInfo", "BackendError",
]

__version__ = "0.1.0"

_INTEGRATORS = Registry("integrator", Integrator, {
    "explicit_euler": "integrators.rk:ExplicitEuler",
    "symplectic_euler": "integrators.symplectic:SymplecticEuler",
    "midpoint": "integrators.rk:Midpoint",
    "rk2": "integrators.rk:Heun",
    "rk4": "integrators.rk:RK4",
    "verlet": "integrators.verlet:Verlet",
    "velocity_verlet": "integrators.verlet:VelocityVerlet",
}, group="cloth_sandbox.integrators")

_CONSTRAINTS = Registry("constraint", Constraint, {
    "distance": "constraints.distance:Distance",
    "collision": "constraints.collision:Collision",
}, group="cloth_sandbox.constraints")

register_integrator = _INTEGRATORS.register
register_constraint = _CONSTRAINTS.register


def integrators() -> list[str]:
    """The ids of every available integrator (built-in, installed, registered)."""
    return _INTEGRATORS.names()


def constraints() -> list[str]:
    """The ids of every available constraint."""
    return _CONSTRAINTS.names()


def integrator_class(spec):
    """Resolve an integrator id, ``module:Class``, ``./file.py[:Class]`` or class."""
    return _INTEGRATORS.get(spec)


def constraint_class(spec):
    """Resolve a constraint id, ``module:Class``, ``./file.py[:Class]`` or class."""
    return _CONSTRAINTS.get(spec)


def integrator_plugins() -> list[PluginInfo]:
    return _INTEGRATORS.infos()


def constraint_plugins() -> list[PluginInfo]:
    return _CONSTRAINTS.infos()


from .simulation import Diverged, Simulation
