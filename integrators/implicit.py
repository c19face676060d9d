"""Implicit integrators: backward Euler and BDF2, one Newton step solved by conjugate gradients.

Both solve ``(M - g D - g^2 K) dv = M u + h_f (f + K w)`` for the velocity change, with
``K = df/dx`` (its definite part: compressed springs add no geometric stiffness) and ``D =
df/dv`` at the start of the step and the method's coefficients ``g``, ``h_f`` and
per-particle ``u`` [m/s], ``w`` [m]. The solve needs only the force's Jacobian times a vector
(:meth:`~sandbox.ParticleSystem.force_differential`), never the matrix, and the methods know
nothing else of the physics. Conjugate gradients, preconditioned by the masses, run on the
free particles only (pinned ones have zero inverse mass and zero force differential: Baraff
and Witkin's filter); the mass preconditioner keeps every iterate's total momentum change
equal to the external impulse, so springs conserve momentum even when the solve stops early.

Where the solver loop runs:

- **frame mode** (the CPU, small systems; the whole frame is one serial
  kernel): the CG loop is a runtime ``while`` inside the plan's
  :class:`~sandbox.Once` stage, stopping at the tolerance;
- **step mode** (GPUs, large systems): Taichi parallelises only a kernel's
  outermost loops, so a runtime loop around the matrix-vector product would
  run it on one thread, and a tolerance-driven loop cannot be unrolled at
  compile time (a fixed count of unrolled iterations is a compile per
  iteration and no early stop). The step is then driven from Python (the slow
  path, no plan): one parallel kernel per CG iteration, which returns whether
  it converged.
"""

import math
from typing import Annotated

import taichi as ti
from pydantic import BaseModel, ConfigDict, Field, Strict

from sandbox import runtime
from sandbox import Evaluate, Integrator, Once, StepHistory, Update, register_integrator
from sandbox.kernels import dot3, norm_sqr3, zeros

__all__ = ["BackwardEuler", "BDF2"]

# the solver's scalars, one small field: r.z now, at the start, p.q, r.z after the update
_RZ, _RZ0, _PQ, _RZ_NEW = range(4)
# the step's coefficients: g (the matrix), h_f (the force's weight), and the method's mode
_G, _HF, _MODE = range(3)


class NewtonCGParams(BaseModel):
    """The solver's parameters (checked when a scene loads, with the file's line)."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)
    tolerance: Annotated[float, Field(ge=0, lt=1)] = Field(
        1e-5, description="stop CG when the residual's M^-1 norm falls below this fraction of its start")
    max_iterations: Annotated[int, Strict(), Field(ge=1)] = Field(200, description="at most this many CG iterations a step")


@ti.data_oriented
class NewtonCG(Integrator):
    """One linearised implicit step solved by preconditioned conjugate gradients (a base class).

    Subclasses give, as ``ti.func`` s, :meth:`_coefficients` (``g``, ``h_f`` into ``self._coef``),
    :meth:`_offsets` (``u``, ``w`` of particle ``i``) and :meth:`_advance` (the update from ``dv``).

    Args:
        tolerance: stop CG when the residual's M^-1 norm falls below this fraction of its start.
        max_iterations: at most this many CG iterations a step.
    """

    params_model = NewtonCGParams

    def __init__(self, tolerance: float = 1e-5, max_iterations: int = 200):
        params = NewtonCGParams(tolerance=tolerance, max_iterations=max_iterations)
        self.tolerance, self.max_iterations = float(params.tolerance), params.max_iterations

    def bind(self, system) -> None:
        fp = system.dtype
        # dv (the unknown), residual, search direction, its product, the trial dx and dv, their df
        self.dv, self.r, self.p, self.q = (system.vector_field() for _ in range(4))
        self.dx_trial, self.dv_trial, self.df = (system.vector_field() for _ in range(3))
        self._cg = ti.field(fp, 4)
        self._coef = ti.field(fp, 3)
        self._limits = ti.field(fp, 2)   # tolerance^2, max iterations: runtime values
        self._used = ti.field(ti.i32, ())
        self._after_stages = self._after()
        super().bind(system)
        runtime.write(lambda: self._set_limits(self.tolerance ** 2, self.max_iterations))

    @ti.kernel
    def _set_limits(self, tolerance2: float, iterations: ti.i32):
        self._limits[0], self._limits[1] = tolerance2, ti.cast(iterations, self._limits.dtype)

    def plan(self) -> list | None:
        if not self.system.serial_forces:
            return None   # step mode: the CG loop is driven from Python (see the module docstring)
        s = self.system
        return [Evaluate(s.x, s.v, s.a, 1.0), Once(self._solve, 1.0), Update(self._advance)] + self._after()

    def _after(self) -> list:
        """Stages after the update (bookkeeping)."""
        return []

    @ti.func
    def position_step(self, dt):
        # dx = g dv: dt for backward Euler, 2 dt / 3 for BDF2 (dt / 2 on its trapezoidal start)
        return self._coef[_G]

    def stats(self) -> dict:
        """The last step's solve: ``cg_iterations`` and ``cg_residual`` (the relative residual reached)."""
        rz0 = float(self._cg[_RZ0])
        return {"cg_iterations": int(self._used[None]),
                "cg_residual": math.sqrt(max(float(self._cg[_RZ]), 0.0) / rz0) if rz0 > 0 else 0.0}

    # -- the solve ----------------------------------------------------------------------

    @ti.func
    def _solve(self, dt, t):
        # _begin, then _iterate while not converged, with the one force differential of both in
        # one place (a while loop is serial; in frame mode everything around it is too), so the
        # kernel holds one copy of its code: the same operations as the two, in their order
        s = self.system
        self._begin_trial(dt)
        first = True
        while True:
            s.force_differential(s.x, s.v, self.dx_trial, self.dv_trial, self.df, t, True)
            if first:
                self._begin_rest(dt)
                first = False
            else:
                self._iterate_rest()
            if self._used[None] >= self._limits[1] or self._cg[_RZ] <= self._limits[0] * self._cg[_RZ0]:
                break
            self._iterate_trial()

    @ti.func
    def _begin(self, dt, t):
        # b = M u + h_f (f + K w) with f = m a from the Evaluate stage; dv = 0, r = b, p = M^-1 r
        s = self.system
        self._begin_trial(dt)
        s.force_differential(s.x, s.v, self.dx_trial, self.dv_trial, self.df, t, True)
        self._begin_rest(dt)

    @ti.func
    def _begin_trial(self, dt):
        s = self.system
        self._coefficients(dt)
        ti.loop_config(serialize=s.serial)
        for i in range(s.n):
            self.dx_trial[i] = self._offsets(i, dt)[1]
            self.dv_trial[i] = zeros(s.dtype, 3)

    @ti.func
    def _begin_rest(self, dt):
        s = self.system
        self._cg[_RZ] = 0.0
        ti.loop_config(serialize=s.serial)
        for i in range(s.n):
            r = zeros(s.dtype, 3)
            if s.inv_mass[i] > 0:   # (a and df are zero on pinned particles, u need not be)
                r = s.mass[i] * self._offsets(i, dt)[0] + self._coef[_HF] * (s.mass[i] * s.a[i] + self.df[i])
            self.r[i] = r
            self.dv[i] = zeros(s.dtype, 3)
            self.p[i] = s.inv_mass[i] * r
            self._cg[_RZ] += s.inv_mass[i] * norm_sqr3(r)
        self._cg[_RZ0] = self._cg[_RZ]
        self._used[None] = 0

    @ti.func
    def _iterate(self, dt, t):
        # one preconditioned CG iteration on A = M - g D - g^2 K, A p = M p - df(g^2 p, g p)
        s = self.system
        self._iterate_trial()
        s.force_differential(s.x, s.v, self.dx_trial, self.dv_trial, self.df, t, True)
        self._iterate_rest()

    @ti.func
    def _iterate_trial(self):
        s = self.system
        g = self._coef[_G]
        ti.loop_config(serialize=s.serial)
        for i in range(s.n):
            self.dx_trial[i] = g * g * self.p[i]
            self.dv_trial[i] = g * self.p[i]

    @ti.func
    def _iterate_rest(self):
        s = self.system
        self._cg[_PQ] = 0.0
        ti.loop_config(serialize=s.serial)
        for i in range(s.n):
            q = s.mass[i] * self.p[i] - self.df[i]
            self.q[i] = q
            self._cg[_PQ] += dot3(self.p[i], q)
        alpha = 0.0
        if self._cg[_PQ] > 0:
            alpha = self._cg[_RZ] / self._cg[_PQ]
        self._cg[_RZ_NEW] = 0.0
        ti.loop_config(serialize=s.serial)
        for i in range(s.n):
            self.dv[i] += alpha * self.p[i]
            self.r[i] -= alpha * self.q[i]
            self._cg[_RZ_NEW] += s.inv_mass[i] * norm_sqr3(self.r[i])
        beta = 0.0
        if self._cg[_RZ] > 0:
            beta = self._cg[_RZ_NEW] / self._cg[_RZ]
        ti.loop_config(serialize=s.serial)
        for i in range(s.n):
            self.p[i] = s.inv_mass[i] * self.r[i] + beta * self.p[i]
        self._cg[_RZ] = self._cg[_RZ_NEW]
        if self._cg[_PQ] <= 0:
            self._cg[_RZ] = 0.0   # no descent left (A is SPD on the free particles): stop
        self._used[None] += 1

    # -- step mode: the loop driven from Python -----------------------------------------

    def step(self, system, dt: float) -> None:
        if self._plan is not None:
            return super().step(system, dt)
        t = system.time + dt
        system.eval_acceleration(system.x, system.v, system.a, t)
        done, used = self._begin_kernel(dt, t), 0
        while not done and used < self.max_iterations:
            done, used = self._iterate_kernel(dt, t), used + 1
        self._advance_kernel(dt)

    # (the kernels' loops must stay at their top level to run in parallel: no `if` around them)
    @ti.kernel
    def _begin_kernel(self, dt: float, t: float) -> ti.i32:
        self._begin(dt, t)
        return self._converged()

    @ti.kernel
    def _iterate_kernel(self, dt: float, t: float) -> ti.i32:
        self._iterate(dt, t)
        return self._converged()

    @ti.func
    def _converged(self):
        return ti.cast(self._cg[_RZ] <= self._limits[0] * self._cg[_RZ0], ti.i32)

    @ti.kernel
    def _advance_kernel(self, dt: float):
        ti.loop_config(serialize=self.system.serial)
        for p in range(self.system.n):
            self._advance(p, dt)
        for k in ti.static(range(len(self._after_stages))):
            self._after_stages[k].func(dt)


@register_integrator("backward_euler")
@ti.data_oriented
class BackwardEuler(NewtonCG):
    """Backward (implicit) Euler, linearised: one Newton step a time step, solved by conjugate gradients.

    ``(M - dt D - dt^2 K) dv = dt (f + dt K v)``, then ``v += dv`` and ``x += dt v``, with
    ``K``, ``D`` the force's Jacobians at the start of the step and the forces at ``t + dt``
    (Baraff and Witkin, SIGGRAPH 1998, eq. 18; see :mod:`integrators.implicit`).

    Order 1, one acceleration evaluation and ``1 + iterations`` Jacobian products per step.
    Unconditionally stable on linear problems: on the undamped oscillator each step
    multiplies the energy by exactly ``1 / (1 + (w dt)^2)``, numerical damping that grows
    with ``dt`` (the mirror image of explicit Euler's ``1 + (w dt)^2``).

    Args:
        tolerance: stop CG when the residual's M^-1 norm falls below this fraction of its start.
        max_iterations: at most this many CG iterations a step.
    """

    order, evaluations = 1, 1

    @ti.func
    def _coefficients(self, dt):
        self._coef[_G], self._coef[_HF] = dt, dt

    @ti.func
    def _offsets(self, i, dt):
        # u = 0, w = dt v
        return zeros(self.system.dtype, 3), dt * self.system.v[i]

    @ti.func
    def _advance(self, p, dt):
        # v += dv ; x += dt v
        s = self.system
        s.v[p] += self.dv[p]
        s.x[p] += dt * s.v[p]


@register_integrator("bdf2")
@ti.data_oriented
class BDF2(NewtonCG):
    """BDF2 (second-order backward differentiation), linearised: one Newton step solved by CG.

    ``x+ = (4 x - x-)/3 + g v+`` and ``v+ = (4 v - v-)/3 + g a(x+, v+)`` with ``g = 2 dt / 3``,
    linearised at the start of the step: ``(M - g D - g^2 K) dv = M (v - v-)/3 + g (f + K w)``,
    ``w = (x - x-)/3 + g v`` (Choi and Ko, SIGGRAPH 2002). The first step, and the first after
    a change of ``dt`` or a :meth:`reset`, is the linearised trapezoidal rule ``(M - dt/2 D -
    dt^2/4 K) dv = dt (f + K dt/2 v)``, ``x += dt/2 (v + v+)``, exact for a constant force.

    Order 2, one acceleration evaluation and ``1 + iterations`` Jacobian products per step;
    A-stable (the energy of the undamped oscillator decays at every ``dt``, less than backward
    Euler's for small ``w dt``). Keeps the previous position and velocity.

    Args:
        tolerance: stop CG when the residual's M^-1 norm falls below this fraction of its start.
        max_iterations: at most this many CG iterations a step.
    """

    order, evaluations = 2, 1

    def bind(self, system) -> None:
        self.x_prev = system.vector_field()
        self.v_prev = system.vector_field()
        self.history = StepHistory(system.dtype)
        super().bind(system)

    def reset(self) -> None:
        self.history.reset()

    def _after(self) -> list:
        return [Once(self.history.remember)]

    @ti.func
    def _coefficients(self, dt):
        # BDF2 with a history taken at this dt, else the trapezoidal start
        self._coef[_MODE] = 0.0
        self._coef[_G], self._coef[_HF] = 0.5 * dt, dt
        if self.history.started[None] == 1 and self.history.dt_prev[None] == dt:
            self._coef[_MODE] = 1.0
            self._coef[_G], self._coef[_HF] = 2.0 / 3.0 * dt, 2.0 / 3.0 * dt

    @ti.func
    def _offsets(self, i, dt):
        s = self.system
        u = zeros(s.dtype, 3)
        w = 0.5 * dt * s.v[i]
        if self._coef[_MODE] > 0:
            u = (s.v[i] - self.v_prev[i]) / 3.0
            w = (s.x[i] - self.x_prev[i]) / 3.0 + self._coef[_G] * s.v[i]
        return u, w

    @ti.func
    def _advance(self, p, dt):
        s = self.system
        x, v = s.x[p], s.v[p]
        v_new = v + self.dv[p]
        if self._coef[_MODE] > 0:
            # x+ = (4x - x-)/3 + g v+, written as x + (x - x-)/3 + g v+ so that a pinned particle
            # (x = x-, v+ = 0) stays where it is to the last bit
            s.x[p] = x + (x - self.x_prev[p]) / 3.0 + self._coef[_G] * v_new
        else:
            s.x[p] = x + 0.5 * dt * (v + v_new)                                  # x += dt/2 (v + v+)
        s.v[p] = v_new
        self.x_prev[p], self.v_prev[p] = x, v
