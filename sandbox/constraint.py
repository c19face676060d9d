"""The constraint plugin contract and the relaxation solver that runs constraints each step.

One step of a :class:`~sandbox.Simulation` is the recipe

1. moving pins and obstacles take their pose for the step;
2. **integrate**: the integrator advances ``x`` and ``v`` (forces, including
   any repulsion :class:`~sandbox.system.ForceTerm`, are seen by every stage);
3. **project**: the positions after the step, ``x_free``, are moved onto the
   constraints by iterated relaxation (every constraint, in scene order,
   obstacles last, ``iterations`` times or until the residual is below the
   tolerance), then friction;
4. **fix velocities**: ``v += (x - x_free) / dt``.

Step 4 is PBD's ``v = (x_new - x_start) / dt`` for symplectic Euler (whose
free step is exactly ``x_free = x_start + dt v``) and keeps the higher-order
velocity of RK methods where nothing was projected. Verlet needs nothing
more: its next step starts from the projected ``x``, and the fix only keeps
the velocity it reports (and feeds to dampers) in step with it.
"""

from typing import Any, ClassVar

import taichi as ti

__all__ = ["Constraint", "ConstraintSolver"]


@ti.data_oriented
class Constraint:
    """Base class of constraint plugins.

    The contract for implementers:

    1. Register with ``@sandbox.register_constraint("my_id")`` (or an entry
       point in the group ``cloth_sandbox.constraints``).
    2. The constructor takes the constraint's scene parameters as keywords.
       Optionally set ``params_model`` to a pydantic model of them: scenes
       are then checked against it on load, with file positions in errors.
    3. ``bind(system)`` is called once: allocate fields there, and add any
       :class:`~sandbox.system.ForceTerm` (a repulsion force) to
       ``system.force_terms`` so every acceleration evaluation sees it.
       Before it, the solver sets ``relaxation`` (``"gauss_seidel"`` or
       ``"jacobi"``) and ``omega`` (Jacobi over-relaxation).
    4. ``begin_step(system, t, dt)`` runs before the integrator's step
       (move obstacles to their pose, clear per-step records).
    5. ``project(system, dt)`` is ONE relaxation pass: move ``system.x``
       towards the constraint, in Taichi kernels, without races (colour the
       constraints, or gather Jacobi corrections per particle) so results are
       the same bit for bit, run to run. Pinned particles (``inv_mass == 0``)
       never move.
       A constraint may also implement ``project_passes(system, dt, n)``, n
       passes in one go (one kernel launch instead of n): the solver uses it
       when this is the only constraint and no tolerance is set. It must give
       the same positions as n calls of ``project``.
    6. ``finish_step(system, dt, x_start, x_free)`` runs once after the
       passes (friction): ``x_start`` holds the positions at the start of the
       step, ``x_free`` those after the integrator, before projection.
    7. ``residual(system)`` returns the largest remaining violation [m].
    8. Optionally, the class method ``check_scene(params, bodies)`` returns
       ``(key path inside the entry, message)`` pairs for parameters that do
       not fit the scene (an index out of range), so ``validate`` reports
       them with their line before anything is built.
    """

    name: ClassVar[str] = ""
    params_model: ClassVar[Any] = None
    relaxation: str = "gauss_seidel"
    omega: float = 1.0

    def bind(self, system) -> None:
        self.system = system

    def begin_step(self, system, t: float, dt: float) -> None:
        """Called before the integrator's step; the default does nothing."""

    def project(self, system, dt: float) -> None:
        """One relaxation pass towards the constraint; the default does nothing."""

    def project_passes(self, system, dt: float, n: int) -> None:
        """``n`` relaxation passes; the default calls :meth:`project` ``n`` times."""
        for _ in range(n):
            self.project(system, dt)

    def finish_step(self, system, dt: float, x_start, x_free) -> None:
        """Called once after the relaxation passes; the default does nothing."""

    def residual(self, system) -> float:
        return 0.0

    @classmethod
    def check_scene(cls, params: dict, bodies: list) -> list[tuple[tuple, str]]:
        """Problems of ``params`` against the scene's (valid) bodies; none by default."""
        return []

    @classmethod
    def describe(cls) -> str:
        doc = (cls.__doc__ or "").strip()
        return doc.splitlines()[0] if doc else cls.__name__


@ti.data_oriented
class ConstraintSolver:
    """Iterated relaxation of position constraints; see the module docstring for the step recipe.

    Args:
        constraints: the constraint instances, in the order they are applied.
        iterations: passes over all constraints per step.
        tolerance: stop early once :meth:`residual` is at most this [m]; 0
            runs every pass and reads nothing back from the device.
        method: ``gauss_seidel`` or ``jacobi`` (handed to each constraint).
        omega: over-relaxation of averaged Jacobi corrections.

    Attributes:
        iterations_used: passes run in the last step.
    """

    def __init__(self, constraints: list, iterations: int = 10, tolerance: float = 0.0,
                 method: str = "gauss_seidel", omega: float = 1.5):
        self.constraints = list(constraints)
        self.iterations, self.tolerance, self.method, self.omega = int(iterations), float(tolerance), method, omega
        self.iterations_used = 0

    def __bool__(self) -> bool:
        return bool(self.constraints)

    def bind(self, system) -> None:
        self.system = system
        self.x_start = ti.Vector.field(3, system.dtype, system.n)
        self.x_free = ti.Vector.field(3, system.dtype, system.n)
        for constraint in self.constraints:
            constraint.relaxation, constraint.omega = self.method, self.omega
            constraint.bind(system)

    @ti.kernel
    def _copy(self, source: ti.template(), target: ti.template()):
        ti.loop_config(serialize=self.system.serial)
        for p in range(source.shape[0]):
            target[p] = source[p]

    @ti.kernel
    def _fix_velocities(self, x: ti.template(), v: ti.template(), inv_dt: float):
        # v += (x_projected - x_free) / dt
        ti.loop_config(serialize=self.system.serial)
        for p in range(x.shape[0]):
            v[p] += (x[p] - self.x_free[p]) * inv_dt

    def begin_step(self, system, t: float, dt: float) -> None:
        self._copy(system.x, self.x_start)
        for constraint in self.constraints:
            constraint.begin_step(system, t, dt)

    def project(self, system, dt: float) -> None:
        """Relax every constraint, apply friction, then correct the velocities."""
        self._copy(system.x, self.x_free)
        if len(self.constraints) == 1 and self.tolerance <= 0:
            self.constraints[0].project_passes(system, dt, self.iterations)
            self.iterations_used = self.iterations
        for k in range(self.iterations if len(self.constraints) > 1 or self.tolerance > 0 else 0):
            for constraint in self.constraints:
                constraint.project(system, dt)
            self.iterations_used = k + 1
            if self.tolerance > 0 and self.residual(system) <= self.tolerance:
                break
        for constraint in self.constraints:
            constraint.finish_step(system, dt, self.x_start, self.x_free)
        self._fix_velocities(system.x, system.v, 1.0 / dt)

    def residual(self, system) -> float:
        """The largest violation of any constraint at the current positions [m]."""
        return max((float(c.residual(system)) for c in self.constraints), default=0.0)
