"""Position (Störmer) Verlet and velocity Verlet."""

import taichi as ti

from sandbox import Integrator, register_integrator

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
        super().bind(system)
        self.a_prev = ti.Vector.field(3, system.dtype, system.n)
        self.reset()

    def reset(self) -> None:
        self.dt_prev = None

    @ti.kernel
    def _start(self, x: ti.template(), v: ti.template(), a: ti.template(), dt: float):
        # x(dt) = x0 + dt v0 + dt^2/2 a0
        ti.loop_config(serialize=self.system.serial)
        for p in range(x.shape[0]):
            x[p] += dt * v[p] + 0.5 * dt * dt * a[p]
            v[p] += dt * a[p]
            self.a_prev[p] = a[p]

    @ti.kernel
    def _advance(self, x: ti.template(), v: ti.template(), a: ti.template(), dt: float, dt_prev: float):
        # d_n = x_n - x_{n-1} (rescaled to dt);  x_{n+1} = x_n + d_n + dt^2 a_n
        ti.loop_config(serialize=self.system.serial)
        for p in range(x.shape[0]):
            d = dt * (v[p] - 0.5 * dt_prev * self.a_prev[p]) + dt * dt * a[p]
            x[p] += d
            v[p] = d / dt + 0.5 * dt * a[p]
            self.a_prev[p] = a[p]

    def step(self, system, dt: float) -> None:
        system.eval_acceleration(system.x, system.v, system.a)
        if self.dt_prev is None:
            self._start(system.x, system.v, system.a, dt)
        else:
            self._advance(system.x, system.v, system.a, dt, self.dt_prev)
        self.dt_prev = dt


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
        super().bind(system)
        self.v_pred = ti.Vector.field(3, system.dtype, system.n)
        self.a_new = ti.Vector.field(3, system.dtype, system.n)

    @ti.kernel
    def _drift(self, x: ti.template(), v: ti.template(), a: ti.template(), dt: float):
        # x += dt v + dt^2/2 a ;  v_pred = v + dt a
        ti.loop_config(serialize=self.system.serial)
        for p in range(x.shape[0]):
            x[p] += dt * v[p] + 0.5 * dt * dt * a[p]
            self.v_pred[p] = v[p] + dt * a[p]

    @ti.kernel
    def _kick(self, v: ti.template(), a: ti.template(), dt: float):
        # v += dt/2 (a(t) + a(t + dt))
        ti.loop_config(serialize=self.system.serial)
        for p in range(v.shape[0]):
            v[p] += 0.5 * dt * (a[p] + self.a_new[p])

    def step(self, system, dt: float) -> None:
        system.eval_acceleration(system.x, system.v, system.a)
        self._drift(system.x, system.v, system.a, dt)
        system.eval_acceleration(system.x, self.v_pred, self.a_new, system.time + dt)
        self._kick(system.v, system.a, dt)
