"""Example 3 of docs/plugins.md: backward Euler solved by fixed-point iterations (an implicit-ish method).

Backward Euler is ``v1 = v0 + dt a(x1, v1)``, ``x1 = x0 + dt v1``. Instead of a linear solve,
iterate ``v <- v0 + dt a(x0 + dt v, v)`` a fixed number of times from ``v = v0``: each
iteration is one :class:`sandbox.Evaluate` and one :class:`sandbox.Update`, unrolled at compile
time, so the whole solve compiles into the simulation's kernel. The iteration contracts only
while ``dt^2 |df/dx| / m + dt |df/dv| / m < 1`` (for a spring, ``w dt < 1``): unlike true backward
Euler it is not stable at every step, which ``cloth-sandbox check`` measures.
"""

import taichi as ti

import sandbox


@sandbox.register_integrator("fixed_point_euler")
@ti.data_oriented
class FixedPointEuler(sandbox.Integrator):
    """Backward Euler by fixed-point iterations (order 1; `iterations` evaluations per step)."""

    order = 1

    def __init__(self, iterations: int = 4):
        if isinstance(iterations, bool) or not isinstance(iterations, int) or iterations < 1:
            raise ValueError(f"iterations must be a whole number >= 1, got {iterations!r}")
        self.iterations = iterations
        self.evaluations = iterations  # an instance may refine the declared class attribute

    def bind(self, system):
        n, fp = system.n, system.dtype
        self.x0, self.v0 = ti.Vector.field(3, fp, n), ti.Vector.field(3, fp, n)
        self.xk, self.vk = ti.Vector.field(3, fp, n), ti.Vector.field(3, fp, n)
        self.ak = ti.Vector.field(3, fp, n)
        super().bind(system)

    def plan(self):
        stages = [sandbox.Update(self._start)]
        for _ in range(self.iterations):
            stages += [sandbox.Evaluate(self.xk, self.vk, self.ak, 1.0), sandbox.Update(self._iterate)]
        return stages + [sandbox.Update(self._commit)]

    @ti.func
    def _start(self, p, dt):
        # the guess: the explicit step's position, the old velocity
        self.x0[p], self.v0[p] = self.system.x[p], self.system.v[p]
        self.vk[p] = self.system.v[p]
        self.xk[p] = self.system.x[p] + dt * self.system.v[p]

    @ti.func
    def _iterate(self, p, dt):
        # v <- v0 + dt a(x, v);  x <- x0 + dt v
        self.vk[p] = self.v0[p] + dt * self.ak[p]
        self.xk[p] = self.x0[p] + dt * self.vk[p]

    @ti.func
    def _commit(self, p, dt):
        self.system.x[p], self.system.v[p] = self.xk[p], self.vk[p]
