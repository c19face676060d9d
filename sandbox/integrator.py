"""The integrator plugin contract and the generic explicit Runge–Kutta method."""


from dataclasses import dataclass
from fractions import Fraction
from typing import Any, Callable, ClassVar

import taichi as ti

from . import runtime

__all__ = ["Integrator", "ButcherTableau", "ExplicitRK", "Evaluate", "Differential", "Update", "Once", "StepHistory"]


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
        """One step of the plan inside a compiled kernel (the simulation's step calls it)."""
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
    """

    tableau: ClassVar[ButcherTableau]

    def bind(self, system) -> None:
        tab = self.tableau
        # k_i = (kx_i, kv_i): velocity and acceleration at stage i. A stage with an
        # all-zero row of 'a' is evaluated on the current state itself.
        self._on_state = [all(x == 0 for x in row) for row in tab.a]
        self.kx = [system.v if here else system.vector_field() for here in self._on_state]
        self.kv = [system.vector_field() for _ in range(tab.stages)]
        self.xt = system.vector_field() if not all(self._on_state) else system.x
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
        dx = ti.Vector.zero(self.system.dtype, 3)
        dv = ti.Vector.zero(self.system.dtype, 3)
        for j in ti.static(range(i)):
            if ti.static(self.tableau.a[i][j] != 0.0):
                dx += self.tableau.a[i][j] * self.kx[j][p]
                dv += self.tableau.a[i][j] * self.kv[j][p]
        self.xt[p] = self.system.x[p] + dt * dx
        self.kx[i][p] = self.system.v[p] + dt * dv

    @ti.func
    def _combine(self, p, dt):
        # y_{n+1} = y_n + dt sum_i b_i k_i
        dx = ti.Vector.zero(self.system.dtype, 3)
        dv = ti.Vector.zero(self.system.dtype, 3)
        for i in ti.static(range(self.tableau.stages)):
            if ti.static(self.tableau.b[i] != 0.0):
                dx += self.tableau.b[i] * self.kx[i][p]
                dv += self.tableau.b[i] * self.kv[i][p]
        self.system.x[p] += dt * dx
        self.system.v[p] += dt * dv


def _no_arg(stage) -> bool:
    return stage.arg is None


def _timed(stage) -> bool:
    return stage.c is not None
