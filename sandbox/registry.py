"""The plugin registries: integrators and constraints, by id, module path, file or entry point.

Built-ins are named here as lazy ``"module:Class"`` strings; a plugin registers itself with
:func:`register_integrator` / :func:`register_constraint` or an entry point.
"""

from .constraint import Constraint
from .integrator import Integrator
from .plugins import PluginInfo, Registry

__all__ = ["INTEGRATORS", "CONSTRAINTS", "register_integrator", "register_constraint", "integrators",
           "constraints", "integrator_class", "constraint_class", "integrator_plugins", "constraint_plugins"]

INTEGRATORS = Registry("integrator", Integrator, {
    "explicit_euler": "integrators.rk:ExplicitEuler",
    "symplectic_euler": "integrators.symplectic:SymplecticEuler",
    "midpoint": "integrators.rk:Midpoint",
    "rk2": "integrators.rk:Heun",
    "rk4": "integrators.rk:RK4",
    "verlet": "integrators.verlet:Verlet",
    "velocity_verlet": "integrators.verlet:VelocityVerlet",
    "backward_euler": "integrators.implicit:BackwardEuler",
    "bdf2": "integrators.implicit:BDF2",
}, group="cloth_sandbox.integrators")

CONSTRAINTS = Registry("constraint", Constraint, {
    "distance": "constraints.distance:Distance",
    "self_collision": "constraints.self_collision:SelfCollision",
    "xpbd": "constraints.xpbd:XPBD",
}, group="cloth_sandbox.constraints", moved={
    "collision": "obstacles collide by themselves (remove this entry and list them under the scene's "
                 "obstacles: key; cloth against itself is 'self_collision')",
})

register_integrator = INTEGRATORS.register
register_constraint = CONSTRAINTS.register


def integrators() -> list[str]:
    """The ids of every available integrator (built-in, installed, registered)."""
    return INTEGRATORS.names()


def constraints() -> list[str]:
    """The ids of every available constraint."""
    return CONSTRAINTS.names()


def integrator_class(spec):
    """Resolve an integrator id, ``module:Class``, ``./file.py[:Class]`` or class."""
    return INTEGRATORS.get(spec)


def constraint_class(spec):
    """Resolve a constraint id, ``module:Class``, ``./file.py[:Class]`` or class."""
    return CONSTRAINTS.get(spec)


def integrator_plugins() -> list[PluginInfo]:
    return INTEGRATORS.infos()


def constraint_plugins() -> list[PluginInfo]:
    return CONSTRAINTS.infos()
