"""Position (Störmer) Verlet and velocity Verlet."""

import taichi as ti

from sandbox import Evaluate, Integrator, Once, StepHistory, Update, register_integrator
from sandbox.integrator import stage_loop_fits

__all__ = ["Verlet", "VelocityVerlet"]


@register_integrator("verlet")
@ti.data_oriented
class Verlet(Integrator):
    """Position (Störmer) Verlet: x(t + dt) = 2 x(t) - x(t - dt) + dt^2 a(t).

    Order 2, one evaluation per step; symplectic, stable for ``w dt < 2``.
    Starts with the lecture's step ``x(dt) = x0 + dt v0 + dt^2/2 a0``. The
    velocity it reports (and feeds to dampers) is the second-order estimate
    ``v(t + dt) = (x(t + dt) - x(t)) / dt + dt/2 a(t)``.

    The previous position is kept as the displacement ``x(t) - x(t - dt) =
    dt v(t) - dt^2/2 a(t - dt)`` (the summed form): algebraically the same
    recursion, but in f32 it does not lose the step's displacement against a
    large ``x``. Because the displacement is read back from ``v``, a
    constraint's velocity fix ``v += (x_projected - x) / dt`` is exactly
    Verlet's "the projected position becomes x(t)". A change of dt scales the
    previous displacement by ``dt / dt_old`` (time-corrected Verlet).
    Verlet, Phys. Rev. 159 (1967) 98; Hairer, Lubich, Wanner, Acta Numerica 12 (2003).
    """

    order, evaluations = 2, 1

    def bind(self, system) -> None:
        self.a_prev = system.vector_field()
        self.history = StepHistory(system.dtype)
        super().bind(system)

    def reset(self) -> None:
        self.history.reset()

    def plan(self) -> list:
        s = self.system
        return [Evaluate(s.x, s.v, s.a), Update(self._advance), Once(self.history.remember)]

    @ti.func
    def _advance(self, p, dt):
        x, v, a = ti.static(self.system.x, self.system.v, self.system.a)
        if self.history.started[None] == 0:
            # x(dt) = x0 + dt v0 + dt^2/2 a0
            x[p] += dt * v[p] + 0.5 * dt * dt * a[p]
            v[p] += dt * a[p]
        else:
            # d_n = x_n - x_{n-1} (rescaled to dt);  x_{n+1} = x_n + d_n + dt^2 a_n
            d = dt * (v[p] - 0.5 * self.history.dt_prev[None] * self.a_prev[p]) + dt * dt * a[p]
            x[p] += d
            v[p] = d / dt + 0.5 * dt * a[p]
        self.a_prev[p] = a[p]


@register_integrator("velocity_verlet")
@ti.data_oriented
class VelocityVerlet(Integrator):
    """Velocity Verlet: x += dt v + dt^2/2 a(t), v += dt/2 (a(t) + a(t + dt)).

    Order 2; symplectic without damping, stable for ``w dt < 2``. Two
    evaluations per step: the start-of-step acceleration is evaluated afresh
    rather than reused, so projections, pins and live parameter changes never
    leave it stale. Dampers and drag see the predicted velocity ``v + dt a(t)``
    in the second evaluation, which keeps the method second order with
    velocity-dependent forces (the half-step velocity would make it first
    order) and changes nothing without them. Swope et al., J. Chem. Phys. 76
    (1982) 637.
    """

    order, evaluations = 2, 2

    def bind(self, system) -> None:
        self.v_pred = system.vector_field()
        self.a_new = system.vector_field()
        super().bind(system)

    def plan(self) -> list:
        s = self.system
        return [Evaluate(s.x, s.v, s.a), Update(self._drift), Evaluate(s.x, self.v_pred, self.a_new, 1.0),
                Update(self._kick)]

    def _looped(self) -> bool:
        return stage_loop_fits(self.system)

    @ti.func
    def advance(self, dt, t):
        # in frame mode both evaluations run through one copy of the force code, at (x, v_pred),
        # which is v at the first (what the plan does, operation for operation; see ExplicitRK)
        if ti.static(self._looped()):
            s = self.system
            for p in range(s.n):
                self.v_pred[p] = s.v[p]
            for r in range(2):
                s.accelerations(s.x, self.v_pred, self.a_new, t + r * dt)
                if r == 0:
                    for p in range(s.n):
                        s.a[p] = self.a_new[p]
                        self._drift(p, dt)
                else:
                    for p in range(s.n):
                        self._kick(p, dt)
        else:
            self._advance_plan(dt, t)

    @ti.func
    def _drift(self, p, dt):
        # x += dt v + dt^2/2 a ;  v_pred = v + dt a
        x, v, a = ti.static(self.system.x, self.system.v, self.system.a)
        x[p] += dt * v[p] + 0.5 * dt * dt * a[p]
        self.v_pred[p] = v[p] + dt * a[p]

    @ti.func
    def _kick(self, p, dt):
        # v += dt/2 (a(t) + a(t + dt))
        self.system.v[p] += 0.5 * dt * (self.system.a[p] + self.a_new[p])
