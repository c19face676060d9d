"""Example 2 of docs/plugins.md: a method with its own Taichi code, as a plan (compiled into the step)."""

import taichi as ti

import sandbox


@sandbox.register_integrator("leapfrog_kdk")
@ti.data_oriented
class KickDriftKick(sandbox.Integrator):
    """Leapfrog, kick-drift-kick: symplectic, order 2, two evaluations per step."""

    order, evaluations = 2, 2

    def bind(self, system):
        self.a_end = ti.Vector.field(3, system.dtype, system.n)  # scratch fields: in bind, never in a step
        super().bind(system)                                      # sets self.system, builds the plan

    def plan(self):
        s = self.system
        return [sandbox.Evaluate(s.x, s.v, s.a),                   # a(x_n, v_n, t)
                sandbox.Update(self._kick_drift),
                sandbox.Evaluate(s.x, s.v, self.a_end, 1.0),        # a(x_n+1, v_n+1/2, t + dt)
                sandbox.Update(self._kick)]

    @ti.func
    def _kick_drift(self, p, dt):
        # v_n+1/2 = v_n + dt/2 a_n ;  x_n+1 = x_n + dt v_n+1/2
        self.system.v[p] += 0.5 * dt * self.system.a[p]
        self.system.x[p] += dt * self.system.v[p]

    @ti.func
    def _kick(self, p, dt):
        # v_n+1 = v_n+1/2 + dt/2 a_n+1
        self.system.v[p] += 0.5 * dt * self.a_end[p]
