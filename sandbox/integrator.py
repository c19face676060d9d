"""The integrator plugin contract and the generic explicit Runge–Kutta method."""


from dataclasses import dataclass
from fractions import Fraction
from typing import ClassVar

import taichi as ti

__all__ = ["Integrator", "ButcherTableau", "ExplicitRK"]


@ti.data_oriented
class Integrator:
    """Base class of integrator plugins.

    The contract for implementers:

    1. Register the class with ``@sandbox.register_integrator("my_id")`` (or an
       entry point in the group ``cloth_sandbox.integrators``).
    2. Set the class attributes ``order`` (global order of accuracy) and
       ``evaluations`` (acceleration evaluations per step), and give a docstring
       whose first line describes the method.
    3. ``bind(system)`` is called once per system (and again after
       :meth:`reset`): allocate every scratch field there. ``step`` must not
       allocate, and must not copy state to numpy.
    4. ``step(system, dt)`` advances ``system.x`` and ``system.v`` by ``dt``
       [s]. It learns about the physics only through
       ``system.eval_acceleration(x, v, a, t)`` on fields it passes in.
    5. A method that keeps history (like Verlet's previous position) restarts
       it in ``reset()``; the simulation calls it when the state is changed from
       outside (reset, integrator switch, a dragged particle).
    6. Constraint projection happens after ``step``; the simulation then adds
       the projection's displacement divided by ``dt`` to ``system.v``, which
       is exact for velocity-carrying methods. Methods that derive velocity
       from positions should derive it from ``system.x`` as it stands at the
       start of the next step.
    7. Optional, for speed on the CPU: write particle loops as
       ``for p in range(x.shape[0])`` preceded by
       ``ti.loop_config(serialize=self.system.serial)``. Launching a parallel
       loop costs more than a small system's whole loop; the flag is False
       on GPUs and for large systems.

    Attributes:
        name: the registered id (set by the decorator).
        order: global order of accuracy.
        evaluations: acceleration evaluations per step.
    """

    name: ClassVar[str] = ""
    order: ClassVar[int] = 1
    evaluations: ClassVar[int] = 1

    def bind(self, system) -> None:
        self.system = system

    def reset(self) -> None:
        """Forget any history; the next step starts from ``system.x`` and ``system.v``."""

    def step(self, system, dt: float) -> None:
        raise NotImplementedError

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
    ``y_{n+1} = y_n + dt * sum_i b_i k_i``. The stage kernel is generated
    from the tableau at compile time: zero coefficients cost nothing.
    """

    tableau: ClassVar[ButcherTableau]

    def bind(self, system) -> None:
        super().bind(system)
        tab, n, fp = self.tableau, system.n, system.dtype
        # k_i = (kx_i, kv_i): velocity and acceleration at stage i. A stage with an
        # all-zero row of 'a' is evaluated on the current state itself.
        self._first_row_zero = [all(x == 0 for x in row) for row in tab.a]
        self.kx = [system.v if zero else ti.Vector.field(3, fp, n) for zero in self._first_row_zero]
        self.kv = [ti.Vector.field(3, fp, n) for _ in range(tab.stages)]
        self.xt = ti.Vector.field(3, fp, n) if not all(self._first_row_zero) else system.x

    @ti.kernel
    def _trial(self, x: ti.template(), v: ti.template(), dt: float, i: ti.template()):
        # xt = x + dt sum_j a_ij kx_j ;  kx_i = v + dt sum_j a_ij kv_j
        ti.loop_config(serialize=self.system.serial)
        for p in range(x.shape[0]):
            dx = ti.Vector.zero(float, 3)
            dv = ti.Vector.zero(float, 3)
            for j in ti.static(range(i)):
                if ti.static(self.tableau.a[i][j] != 0.0):
                    dx += self.tableau.a[i][j] * self.kx[j][p]
                    dv += self.tableau.a[i][j] * self.kv[j][p]
            self.xt[p] = x[p] + dt * dx
            self.kx[i][p] = v[p] + dt * dv

    @ti.kernel
    def _combine(self, x: ti.template(), v: ti.template(), dt: float):
        # y_{n+1} = y_n + dt sum_i b_i k_i
        ti.loop_config(serialize=self.system.serial)
        for p in range(x.shape[0]):
            dx = ti.Vector.zero(float, 3)
            dv = ti.Vector.zero(float, 3)
            for i in ti.static(range(self.tableau.stages)):
                if ti.static(self.tableau.b[i] != 0.0):
                    dx += self.tableau.b[i] * self.kx[i][p]
                    dv += self.tableau.b[i] * self.kv[i][p]
            x[p] += dt * dx
            v[p] += dt * dv

    def step(self, system, dt: float) -> None:
        t0 = system.time
        for i in range(self.tableau.stages):
            if self._first_row_zero[i]:
                system.eval_acceleration(system.x, system.v, self.kv[i], t0)
            else:
                self._trial(system.x, system.v, dt, i)
                system.eval_acceleration(self.xt, self.kx[i], self.kv[i], t0 + self.tableau.c[i] * dt)
        self._combine(system.x, system.v, dt)
