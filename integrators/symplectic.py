"""Symplectic (semi-implicit) Euler: the loop of the lecture."""

import taichi as ti

from sandbox import Evaluate, Integrator, Update, register_integrator

__all__ = ["SymplecticEuler"]


@register_integrator("symplectic_euler")
@ti.data_oriented
class SymplecticEuler(Integrator):
    """Symplectic Euler: v += dt a(x, v), then x += dt v with the new velocity.

    Order 1, one evaluation per step. Energy stays bounded on oscillators for
    ``w dt < 2``. Hairer, Lubich, Wanner, *Geometric Numerical Integration*, I.1.
    """

    order, evaluations = 1, 1

    def plan(self) -> list:
        s = self.system
        return [Evaluate(s.x, s.v, s.a), Update(self._kick_drift)]

    @ti.func
    def _kick_drift(self, p, dt):
        x, v, a = ti.static(self.system.x, self.system.v, self.system.a)
        v[p] += dt * a[p]
        x[p] += dt * v[p]
