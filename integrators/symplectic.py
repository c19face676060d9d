"""Symplectic (semi-implicit) Euler: the loop of the lecture."""

import taichi as ti

from sandbox import Integrator, register_integrator

__all__ = ["SymplecticEuler"]


@register_integrator("symplectic_euler")
@ti.data_oriented
class SymplecticEuler(Integrator):
    """Symplectic Euler: v += dt a(x, v), then x += dt v with the new velocity.

    Order 1, one evaluation per step. Energy stays bounded on oscillators for
    ``w dt < 2``. Hairer, Lubich, Wanner, *Geometric Numerical Integration*, I.1.
    """

    order, evaluations = 1, 1

    @ti.kernel
    def _kick_drift(self, x: ti.template(), v: ti.template(), a: ti.template(), dt: float):
        ti.loop_config(serialize=self.system.serial)
        for p in range(x.shape[0]):
            v[p] += dt * a[p]
            x[p] += dt * v[p]

    def step(self, system, dt: float) -> None:
        system.eval_acceleration(system.x, system.v, system.a)
        self._kick_drift(system.x, system.v, system.a, dt)
