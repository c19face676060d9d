"""The integrator plugin contract and the generic explicit Runge–Kutta method."""


from dataclasses import dataclass
from fractions import Fraction
from typing import Any, Callable, ClassVar

import taichi as ti

from . import runtime
from .kernels import zeros

__all__ = ["Integrator", "ButcherTableau", "ExplicitRK", "Evaluate", "Differential", "Update", "Once", "StepHistory",
           "STAGE_LOOP_PARTICLES", "stage_loop_fits"]

#: in frame mode, systems of up to this many particles run an explicit Runge-Kutta method's stages
#: in a runtime loop (see :class:`ExplicitRK`)
STAGE_LOOP_PARTICLES = 2048


def stage_loop_fits(system) -> bool:
    """Whether a method may run its force evaluations in a runtime loop (one copy of the force code in
    the kernel): frame mode (everything serial, so a runtime loop may hold the force loops) and a
    system of up to :data:`STAGE_LOOP_PARTICLES` particles."""
    return system.serial_forces and system.n <= STAGE_LOOP_PARTICLES


@dataclass(frozen=True)
class Evaluate:
    """A stage of an integrator's plan: ``a = a(x, v, t + c dt)`` on the integrator's fields."""

    x: Any
    v: Any
    a: Any
    c: float = 0.0


@dataclass(frozen=True)
class Differential:
    """A stage of an integrator's plan: ``df = (df/dx) dx + (df/dv) dv`` at ``(x, v, t + c dt)`` [N].

    The force's Jacobian times a vector (springs, dampers, drag, and the force terms that offer it),
    zero for pinned particles: what an implicit method's conjugate-gradient solve needs. With
    ``definite`` (the default) the position part is symmetric negative semi-definite, so
    ``M - dt^2 df/dx`` is positive definite (see ``ParticleSystem.force_differential``).
    """

    x: Any
    v: Any
    dx: Any
    dv: Any
    df: Any
    c: float = 0.0
    definite: bool = True


@dataclass(frozen=True)
class Update:
    """A stage of an integrator's plan: ``func(p, dt)`` (or ``func(p, dt, arg)``) for every particle.

    ``func`` is a ``ti.func`` of the integrator; ``arg`` a compile-time value (a stage index).
    """

    func: Callable
    arg: Any = None


@dataclass(frozen=True)
class Once:
    """A stage of an integrator's plan: ``func(dt)`` run once (bookkeeping in 0-d fields, a solve).

    With a node ``c``, ``func(dt, t + c dt)``: for a stage that calls the system's
    ``accelerations`` or ``force_differential`` itself (an implicit method's solver loop).
    """

    func: Callable
    c: float | None = None


@ti.data_oriented
class StepHistory:
    """Whether a method that keeps history has stepped since its last reset, and that step's dt.

    Fields, so a compiled frame carries them from step to step: ``started[None]`` (0 or 1) and
    ``dt_prev[None]`` [s]. Make one in ``bind``, call :meth:`reset` from the method's ``reset``,
    and end the plan with ``Once(history.remember)``.
    """

    def __init__(self, dtype):
        self.started = ti.field(ti.i32, ())
        self.dt_prev = ti.field(dtype, ())
        self.reset()

    def reset(self) -> None:
        runtime.write(lambda: self.started.__setitem__(None, 0))

    @ti.func
    def remember(self, dt):
        self.started[None] = 1
        self.dt_prev[None] = dt


@ti.data_oriented
class Integrator:
    """Base class of integrator plugins.

    The contract for implementers:

    1. Register the class with ``@sandbox.register_integrator("my_id")`` (or an
       entry point in the group ``cloth_sandbox.integrators``). An id that a
       built-in or another plugin has is refused unless ``replace=True``.
    2. Set the class attributes ``order`` (global order of accuracy) and
       ``evaluations`` (acceleration evaluations per step; an instance may set
       its own from its parameters), and give a docstring whose first line
       describes the method. ``cloth-sandbox check`` measures both.
    3. ``bind(system)`` is called once per system: call ``super().bind(system)``
       (it sets ``self.system``) and allocate every scratch field there.
    4. Describe one step of ``dt`` [s] in one of two ways:

       - **a plan** (fast: compiled into the simulation's one kernel per step
         or frame): ``plan()`` returns a list of :class:`Evaluate` (the
         acceleration at a trial state), :class:`Differential` (the force's
         Jacobian times a vector, for implicit methods), :class:`Update` (a
         ``ti.func`` applied to every particle) and :class:`Once` stages (run once,
         optionally at a stage time, e.g. a conjugate-gradient loop) that advance
         ``system.x`` and ``system.v``. State between steps lives in fields
         (a kernel reads Python attributes once, when it compiles).
       - **a Python-level step** (slow: the simulation then runs every step
         from Python): override ``step(system, dt)``, launch your own kernels,
         and see the physics only through
         ``system.eval_acceleration(x, v, a, t)`` on fields you pass in.

       Never allocate or copy state to numpy during a step.
    5. A method that keeps history (like Verlet's previous position) restarts
       it in ``reset()``; the simulation calls it when the state is changed from
       outside (reset, integrator switch, a dragged particle).
    6. Constraint projection happens after the step; the simulation then adds
       the projection's displacement divided by ``dt`` to ``system.v``, which
       is exact for velocity-carrying methods. Methods that derive velocity
       from positions should derive it from ``system.x`` as it stands at the
       start of the next step. Pinned particles (``inv_mass == 0``) get a zero
       acceleration and force differential, and the simulation puts pinned and
       moving particles on their path after every step, so a method needs no
       test for pins (but must not divide by ``mass``).
    7. In kernels, write particle loops as ``for p in range(system.n)``
       preceded by ``ti.loop_config(serialize=system.serial)`` and kernel
       arguments as ``dt: float`` (the run's precision). Launching a parallel
       loop on the CPU costs more than a small system's whole loop.
    8. Never call ``ti.init`` or ``ti.reset`` (cloth-sandbox initialises Taichi
       once; a plugin doing it at import is refused) and never end the process
       (raise an exception: the command line reports it with the plugin's file
       and line, exit code 5). Use only the system's stable attributes (listed
       in :class:`~sandbox.ParticleSystem`'s docstring).

    Attributes:
        name: the registered id (set by the decorator).
        order: global order of accuracy.
        evaluations: acceleration evaluations per step.
        system: the bound :class:`~sandbox.ParticleSystem`.
    """

    name: ClassVar[str] = ""
    order: ClassVar[int] = 1
    evaluations: ClassVar[int] = 1

    def bind(self, system) -> None:
        self.system = system
        self._plan = self.plan()

    def plan(self) -> list | None:
        """The stages of one step (see the class docstring), or None for a Python-level ``step``."""
        return None

    @property
    def fused(self) -> bool:
        """True if the step is a plan that compiles into the simulation's kernel."""
        return getattr(self, "_plan", None) is not None

    def reset(self) -> None:
        """Forget any history; the next step starts from ``system.x`` and ``system.v``."""

    @ti.func
    def position_step(self, dt):
        """``h`` of the step just taken: how a change of the new velocity moves the new position,
        ``dx = h dv`` (``dt`` for every method ending in ``x += dt v``; BDF2's ``2 dt / 3``).

        Constraints are projected with it: the velocity fix is ``(x - x_free) / h`` and a compliant
        constraint's ``alpha / h^2`` (XPBD), so a projected state at rest stays at rest. A method
        whose ``h`` changes at run time keeps it in a field and returns it here.
        """
        return dt

    @ti.kernel
    def _position_step(self, dt: float) -> float:
        return self.position_step(dt)

    def position_step_value(self, dt: float) -> float:
        """:meth:`position_step` from Python, after a step (the slow path projects with it); no kernel
        launch for a method that keeps the default ``dt``."""
        if type(self).position_step is Integrator.position_step:
            return dt
        return float(self._position_step(dt))

    def step(self, system, dt: float) -> None:
        """One step of ``dt`` from Python: the plan, stage by stage (override for a Python-level method)."""
        if self._plan is None:
            raise NotImplementedError(f"{type(self).__name__} defines neither plan() nor step()")
        t = system.time
        for k, stage in enumerate(self._plan):
            if isinstance(stage, Evaluate):
                system.eval_acceleration(stage.x, stage.v, stage.a, t + stage.c * dt)
            elif isinstance(stage, Differential):
                system.eval_force_differential(stage.x, stage.v, stage.dx, stage.dv, stage.df, t + stage.c * dt,
                                               stage.definite)
            else:
                self._run_stage(k, dt, t)

    @ti.func
    def advance(self, dt, t):
        """One step inside a compiled kernel (the simulation's step calls it): the plan, stage by
        stage. A method may compile a step of its own that does what its plan does (as
        :class:`ExplicitRK` does in frame mode)."""
        self._advance_plan(dt, t)

    @ti.func
    def _advance_plan(self, dt, t):
        for k in ti.static(range(len(self._plan))):
            if ti.static(isinstance(self._plan[k], Evaluate)):
                self.system.accelerations(self._plan[k].x, self._plan[k].v, self._plan[k].a,
                                          t + self._plan[k].c * dt)
            elif ti.static(isinstance(self._plan[k], Differential)):
                self.system.force_differential(self._plan[k].x, self._plan[k].v, self._plan[k].dx,
                                               self._plan[k].dv, self._plan[k].df, t + self._plan[k].c * dt,
                                               ti.static(self._plan[k].definite))
            else:
                self._stage(k, dt, t)

    @ti.func
    def _stage(self, k: ti.template(), dt, t):
        if ti.static(isinstance(self._plan[k], Once)):
            if ti.static(not _timed(self._plan[k])):
                self._plan[k].func(dt)
            else:
                self._plan[k].func(dt, t + self._plan[k].c * dt)
        else:
            ti.loop_config(serialize=self.system.serial)
            for p in range(self.system.n):
                if ti.static(_no_arg(self._plan[k])):
                    self._plan[k].func(p, dt)
                else:
                    self._plan[k].func(p, dt, self._plan[k].arg)

    @ti.kernel
    def _run_stage(self, k: ti.template(), dt: float, t: float):
        self._stage(k, dt, t)

    @classmethod
    def describe(cls) -> str:
        doc = (cls.__doc__ or "").strip()
        return doc.splitlines()[0] if doc else cls.__name__


@dataclass(frozen=True)
class ButcherTableau:
    """An explicit Runge–Kutta method as data, checked on construction.

    Args:
        a: stage coefficients, strictly lower triangular (``s`` rows of ``s``).
        b: weights, summing to 1.
        c: nodes; row sums of ``a`` must equal ``c``.
    """

    a: tuple[tuple[float, ...], ...]
    b: tuple[float, ...]
    c: tuple[float, ...]

    def __post_init__(self):
        object.__setattr__(self, "a", tuple(tuple(float(x) for x in row) for row in self.a))
        object.__setattr__(self, "b", tuple(float(x) for x in self.b))
        object.__setattr__(self, "c", tuple(float(x) for x in self.c))
        s = len(self.b)
        if s == 0 or len(self.a) != s or len(self.c) != s or any(len(row) != s for row in self.a):
            raise ValueError(f"a Butcher tableau needs an {s}x{s} 'a', {s} weights 'b' and {s} nodes 'c'")
        if any(self.a[i][j] != 0 for i in range(s) for j in range(i, s)):
            raise ValueError("'a' must be strictly lower triangular for an explicit method")
        if any(abs(sum(row) - ci) > 1e-12 for row, ci in zip(self.a, self.c)):
            raise ValueError("each row of 'a' must sum to the matching node in 'c'")
        if abs(sum(self.b) - 1.0) > 1e-12:
            raise ValueError("the weights 'b' must sum to 1")

    @property
    def stages(self) -> int:
        return len(self.b)

    @classmethod
    def of(cls, a, b, c) -> "ButcherTableau":
        """Build from exact fractions written as strings or numbers (``"1/6"``)."""
        f = lambda x: float(Fraction(x))
        return cls(tuple(tuple(f(x) for x in row) for row in a), tuple(f(x) for x in b), tuple(f(x) for x in c))


@ti.data_oriented
class ExplicitRK(Integrator):
    """Explicit Runge–Kutta method driven by the class attribute ``tableau``.

    For ``y = (x, v)`` and ``y' = (v, a(x, v, t))`` each stage is
    ``k_i = f(y_n + dt * sum_j a_ij k_j, t_n + c_i dt)`` and the step is
    ``y_{n+1} = y_n + dt * sum_i b_i k_i``. The plan is generated from the
    tableau at compile time: zero coefficients cost nothing.

    In frame mode (the CPU's serial frame kernel), for systems of up to :data:`STAGE_LOOP_PARTICLES`
    particles, a method of two or more stages compiles a step of its own that computes what the
    plan does, operation for operation: its stages run in a runtime loop around one force
    evaluation on shared trial fields, so the kernel holds the force code once instead of once
    per stage. On the cape, RK4's frame kernel has 16,600 LLVM instructions instead of 29,500: a
    cold compile took 6 s instead of 18-22 s, and switching to it with a warm cache 1.8 s
    instead of 2.8-3.2 s (2-core VM, this change alone; the README's Performance section has the
    figures since). The price is the copies into and out of the shared fields,
    5-8 % of an RK4 step of a bare 32x32 cloth and 10-15 % at 64x64; larger systems (and step
    mode, whose parallel loops a runtime loop cannot hold) unroll the plan's stages.
    """

    tableau: ClassVar[ButcherTableau]

    def bind(self, system) -> None:
        tab = self.tableau
        s = tab.stages
        # k_i = (kx_i, kv_i): velocity and acceleration at stage i. A stage with an
        # all-zero row of 'a' is evaluated on the current state itself.
        self._on_state = [all(x == 0 for x in row) for row in tab.a]
        self.kx = [system.v if here else system.vector_field() for here in self._on_state]
        self.kv = [system.vector_field() for _ in range(s)]
        self.xt = system.vector_field() if not all(self._on_state) else system.x
        if self._loop_fits(system):
            # the stage loop's trial state and its acceleration, shared by every stage; of the
            # stages' derivatives (in kx, kv) it keeps those that a stage after the next or the
            # combination reads (the next stage's trial reads vt and acc themselves)
            self.vt, self.acc = system.vector_field(), system.vector_field()
            self._keep = [i < s - 1 and (tab.b[i] != 0 or any(tab.a[m][i] != 0 for m in range(i + 2, s)))
                          for i in range(s)]
        super().bind(system)

    def plan(self) -> list:
        system, stages = self.system, []
        for i in range(self.tableau.stages):
            if self._on_state[i]:
                stages.append(Evaluate(system.x, system.v, self.kv[i], 0.0))
            else:
                stages += [Update(self._trial, i), Evaluate(self.xt, self.kx[i], self.kv[i], self.tableau.c[i])]
        return stages + [Update(self._combine)]

    @ti.func
    def _trial(self, p, dt, i: ti.template()):
        # xt = x + dt sum_j a_ij kx_j ;  kx_i = v + dt sum_j a_ij kv_j
        dx = zeros(self.system.dtype, 3)
        dv = zeros(self.system.dtype, 3)
        for j in ti.static(range(i)):
            if ti.static(self.tableau.a[i][j] != 0.0):
                dx += self.tableau.a[i][j] * self.kx[j][p]
                dv += self.tableau.a[i][j] * self.kv[j][p]
        self.xt[p] = self.system.x[p] + dt * dx
        self.kx[i][p] = self.system.v[p] + dt * dv

    @ti.func
    def _combine(self, p, dt):
        # y_{n+1} = y_n + dt sum_i b_i k_i
        dx = zeros(self.system.dtype, 3)
        dv = zeros(self.system.dtype, 3)
        for i in ti.static(range(self.tableau.stages)):
            if ti.static(self.tableau.b[i] != 0.0):
                dx += self.tableau.b[i] * self.kx[i][p]
                dv += self.tableau.b[i] * self.kv[i][p]
        self.system.x[p] += dt * dx
        self.system.v[p] += dt * dv

    # -- frame mode: the stages in a runtime loop ---------------------------------------------

    def _loop_fits(self, system) -> bool:
        return stage_loop_fits(system) and self.tableau.stages > 1

    def _looped(self) -> bool:
        # (decided when the step compiles: tearing can be switched on after bind. Springs break only
        # in an evaluation on the state itself, the plan's first stage)
        return self._loop_fits(self.system) and not self.system.tearing

    @ti.func
    def advance(self, dt, t):
        if ti.static(self._looped()):
            self._stage_loop(dt, t)
        else:
            self._advance_plan(dt, t)

    @ti.func
    def _stage_loop(self, dt, t):
        s = self.system
        for p in range(s.n):   # (serial: frame mode)
            self.xt[p], self.vt[p] = s.x[p], s.v[p]
        for r in range(self.tableau.stages):   # at run time, so the force code compiles once
            s.accelerations(self.xt, self.vt, self.acc, t + self._node(r) * dt)
            for i in ti.static(range(self.tableau.stages)):
                if r == i:   # (outside the particle loop, which then vectorises)
                    for p in range(s.n):
                        self._after_stage(p, dt, i)

    @ti.func
    def _node(self, r):
        c = ti.cast(0.0, self.system.dtype)
        for i in ti.static(range(self.tableau.stages)):
            if r == i:
                c = self.tableau.c[i]
        return c

    @ti.func
    def _after_stage(self, p, dt, i: ti.template()):
        # stage i's derivative is (vt, acc): keep it where a later stage reads it, then make the
        # trial state of stage i + 1 (xt, vt), or after the last stage the step
        a, b, stages = ti.static(self.tableau.a, self.tableau.b, self.tableau.stages)
        if ti.static(self._keep[i]):
            if ti.static(not self._on_state[i]):   # (else kx_i is v itself)
                self.kx[i][p] = self.vt[p]
            self.kv[i][p] = self.acc[p]
        if ti.static(i + 1 < stages):
            dx, dv = self._weighted(p, a[i + 1], i + 1)
            self.xt[p] = self.system.x[p] + dt * dx
            self.vt[p] = self.system.v[p] + dt * dv
        else:
            dx, dv = self._weighted(p, b, i + 1)
            self.system.x[p] += dt * dx
            self.system.v[p] += dt * dv

    @ti.func
    def _weighted(self, p, w: ti.template(), m: ti.template()):
        # sum_j w_j (kx_j, kv_j) over the stages j < m, in the plan's order; stage m - 1 is in vt, acc
        dx = zeros(self.system.dtype, 3)
        dv = zeros(self.system.dtype, 3)
        for j in ti.static(range(m)):
            if ti.static(w[j] != 0.0):
                if ti.static(j == 0):
                    dx += w[j] * self.system.v[p]
                elif ti.static(j == m - 1):
                    dx += w[j] * self.vt[p]
                else:
                    dx += w[j] * self.kx[j][p]
                if ti.static(j == m - 1):
                    dv += w[j] * self.acc[p]
                else:
                    dv += w[j] * self.kv[j][p]
        return dx, dv


def _no_arg(stage) -> bool:
    return stage.arg is None


def _timed(stage) -> bool:
    return stage.c is not None
