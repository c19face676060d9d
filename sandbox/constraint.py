"""The constraint plugin contract and the relaxation solver that runs constraints each step.

One step of a :class:`~sandbox.Simulation` is the recipe

1. moving pins and obstacles take their pose for the step
   (:class:`~sandbox.motion.Kinematics`);
2. **integrate**: the integrator advances ``x`` and ``v`` (forces, including
   any repulsion :class:`~sandbox.forces.ForceTerm`, are seen by every stage);
3. **project**: the positions after the step, ``x_free``, are moved onto the
   constraints (each first prepares for the passes, seeing ``x_free``) by iterated
   relaxation (every constraint, in scene order, obstacle collision last,
   ``iterations`` times or until the residual is below the tolerance), then friction;
4. **fix velocities**: ``v += (x - x_free) / h``, with the integrator's position step ``h``
   (:meth:`~sandbox.Integrator.position_step`: ``dt`` for most methods, ``2 dt / 3`` for BDF2),
   which the passes and the finish receive as their ``dt``.

Step 4 is PBD's ``v = (x_new - x_start) / dt`` for symplectic Euler (whose
free step is exactly ``x_free = x_start + dt v``) and keeps the higher-order
velocity of RK methods where nothing was projected. Verlet needs nothing
more: its next step starts from the projected ``x``, and the fix only keeps
the velocity it reports (and feeds to dampers) in step with it.
"""

from typing import Any, ClassVar

import taichi as ti

from .kernels import copy, copy_fields

__all__ = ["Constraint", "ConstraintSolver"]


@ti.data_oriented
class Constraint:
    """Base class of constraint plugins.

    The contract for implementers:

    1. Register with ``@sandbox.register_constraint("my_id")`` (or an entry
       point in the group ``cloth_sandbox.constraints``). An id that a built-in
       or another plugin has is refused unless ``replace=True``.
    2. The constructor takes the constraint's scene parameters as keywords.
       Optionally set ``params_model`` to a pydantic model of them: scenes
       are then checked against it on load, with file positions in errors.
    3. ``methods`` names the relaxation methods the constraint offers
       (``"gauss_seidel"``: corrections applied at once; ``"jacobi"``:
       corrections averaged per particle, applied after the pass); a scene
       asking for another is refused with a message that says so.
    4. ``bind(system, method, omega)`` is called once, with the scene's
       relaxation method (one of ``methods``) and Jacobi over-relaxation
       ``omega``: call ``super().bind(system, method, omega)`` (it sets
       ``self.system``, ``self.method`` and ``self.omega``), allocate fields
       there, and add any :class:`~sandbox.forces.ForceTerm` (a repulsion
       force) to ``system.force_terms`` so every acceleration evaluation sees it.
       Optionally, ``reset()`` puts back what a run changed in the constraint's own fields (pairs
       that tore); the simulation's ``reset`` calls it.
    5. Write the parts of a step either as ``ti.func`` methods (fast: set
       ``fused = True``; the simulation compiles them into its one kernel
       per step or frame, and the Python-level methods below come for free):

       - ``start(dt)``: before the integrator's step (clear per-step records;
         moving obstacles read ``system.kinematics``);
       - ``prepare(dt)``: optionally, after the integrator and the pins, before the first
         pass: ``system.x`` holds the free positions (a search structure built from where
         the particles are about to be projected);
       - ``relax(dt)``: ONE relaxation pass moving ``system.x`` towards the
         constraint, race-free (colour the constraints, or gather Jacobi
         corrections per particle) so results are the same bit for bit, run
         to run; pinned particles (``inv_mass == 0``) never move. Here and in
         ``finish``, ``dt`` is the integrator's position step ``h``
         (``Integrator.position_step``: ``dt`` for most methods, BDF2's
         ``2 dt / 3``), what a compliance divides by (``alpha / h^2``);
       - ``finish(dt, x_start)``: once after the passes (friction);
         ``x_start`` holds the positions at the start of the step (set
         ``uses_x_start = False`` if it is never read);
       - ``worst()``: returns the largest remaining violation [m];

       or as Python-level methods that launch their own kernels (slow: the
       simulation then runs every step from Python): ``begin_step(system, t,
       dt)``, ``prepare_step(system, dt)`` (optional), ``project(system, dt)`` (one
       pass), ``finish_step(system, dt, x_start)``, ``residual(system)``.
    6. Optionally, a constraint whose projection of a particle reads and moves that particle
       alone (an obstacle) sets ``particle_local = True`` and offers the ``ti.func`` s
       ``relax_particle(p, dt)`` (one pass, for particle ``p``) and ``finish_particle(p, dt,
       x_start)``. When every constraint of a scene is local and no tolerance is set, the
       solver runs each particle's passes, friction and velocity fix in one loop over the
       particles instead of a loop a pass (the same operations per particle, so the same
       result, bit for bit).
    7. Optionally, the class method ``check_scene(params, bodies)`` returns
       ``(key path inside the entry, message)`` pairs for parameters that do
       not fit the scene (an index out of range), so ``validate`` reports
       them with their line before anything is built. ``params`` is the
       validated ``params_model`` instance (the raw mapping without a model).
    7. Never call ``ti.init`` or ``ti.reset`` and never end the process (raise
       an exception: the command line reports it with the plugin's file and
       line, exit code 5); use only the system's stable attributes (listed in
       :class:`~sandbox.ParticleSystem`'s docstring) and allocate fields only
       in ``bind``.
    """

    name: ClassVar[str] = ""
    params_model: ClassVar[Any] = None
    #: True when start/relax/finish/worst are ti.funcs that compile into the simulation's step
    fused: ClassVar[bool] = False
    #: False when ``finish`` never reads ``x_start`` (the solver then skips copying it)
    uses_x_start: bool = True
    #: the relaxation methods this constraint implements
    methods: ClassVar[tuple[str, ...]] = ("gauss_seidel",)
    #: True when relax_particle / finish_particle exist (see the contract, item 6)
    particle_local: ClassVar[bool] = False

    def bind(self, system, method: str = "gauss_seidel", omega: float = 1.0) -> None:
        self.system, self.method, self.omega = system, method, float(omega)

    def reset(self) -> None:
        """Back to the scene's start (``Simulation.reset``); nothing by default."""

    # -- the fused parts (ti.funcs; the defaults do nothing) ------------------------

    @ti.func
    def start(self, dt):
        pass

    @ti.func
    def prepare(self, dt):
        pass

    @ti.func
    def relax(self, dt):
        pass

    @ti.func
    def finish(self, dt, x_start: ti.template()):
        pass

    @ti.func
    def worst(self):
        return 0.0

    # -- the Python-level parts (for a fused constraint: its ti.funcs in a kernel) ------

    def begin_step(self, system, t: float, dt: float) -> None:
        """Called before the integrator's step."""
        if self.fused:
            self._start(dt)

    def prepare_step(self, system, dt: float) -> None:
        """Called after the integrator's step, before the first pass."""
        if self.fused:
            self._prepare(dt)

    def project(self, system, dt: float) -> None:
        """One relaxation pass towards the constraint."""
        if self.fused:
            self._relax(dt)

    def finish_step(self, system, dt: float, x_start) -> None:
        """Called once after the relaxation passes."""
        if self.fused:
            self._finish(dt, x_start)

    def residual(self, system) -> float:
        """The largest remaining violation [m]."""
        return float(self._worst()) if self.fused else 0.0

    @ti.kernel
    def _start(self, dt: float):
        self.start(dt)

    @ti.kernel
    def _prepare(self, dt: float):
        self.prepare(dt)

    @ti.kernel
    def _relax(self, dt: float):
        self.relax(dt)

    @ti.kernel
    def _finish(self, dt: float, x_start: ti.template()):
        self.finish(dt, x_start)

    @ti.kernel
    def _worst(self) -> float:
        return self.worst()

    @classmethod
    def check_scene(cls, params: dict, bodies: list) -> list[tuple[tuple, str]]:
        """Problems of ``params`` (validated) against the scene's (valid) bodies; none by default."""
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
        method: ``gauss_seidel`` or ``jacobi`` (handed to each constraint's ``bind``; every
            constraint must offer it).
        omega: over-relaxation of averaged Jacobi corrections.

    Attributes:
        iterations_used: passes run in the last step.
    """

    def __init__(self, constraints: list, iterations: int = 10, tolerance: float = 0.0,
                 method: str = "gauss_seidel", omega: float = 1.5):
        self.constraints = list(constraints)
        self.iterations, self.tolerance, self.method, self.omega = int(iterations), float(tolerance), method, omega
        self._iterations_used = 0

    def __bool__(self) -> bool:
        return bool(self.constraints)

    @property
    def fused(self) -> bool:
        return all(c.fused for c in self.constraints)

    @property
    def uses_x_start(self) -> bool:
        return any(c.uses_x_start for c in self.constraints)

    @property
    def particle_local(self) -> bool:
        """Every constraint is particle-local and no tolerance asks for a residual between passes: the
        passes, friction and velocity fix run as one loop over the particles (:meth:`project_local`)."""
        return bool(self.constraints) and self.tolerance <= 0 and all(c.particle_local for c in self.constraints)

    def bind(self, system) -> None:
        self.system = system
        self.x_start = ti.Vector.field(3, system.dtype, system.n)
        self.x_free = ti.Vector.field(3, system.dtype, system.n)
        self._used = ti.field(ti.i32, ())
        for constraint in self.constraints:
            offered = type(constraint).methods
            if self.method not in offered:
                raise ValueError(f"constraint '{type(constraint).name or type(constraint).__name__}' offers "
                                 f"only {' and '.join(offered)} relaxation, not {self.method}")
            constraint.bind(system, self.method, self.omega)

    def reset(self) -> None:
        """Every constraint back to the scene's start (torn pairs mended)."""
        for constraint in self.constraints:
            constraint.reset()

    @property
    def iterations_used(self) -> int:
        """Passes run in the last step."""
        if self._iterations_used is None:  # counted in a compiled step: read when asked
            self._iterations_used = int(self._used[None])
        return self._iterations_used

    # -- the fused parts --------------------------------------------------------------

    @ti.func
    def start(self, dt):
        """Before the integrator: remember the positions, let each constraint prepare."""
        if ti.static(self.uses_x_start):
            copy(self.system.x, self.x_start, self.system.serial)
        for c in ti.static(self.constraints):
            c.start(dt)

    @ti.func
    def prepare(self, dt):
        """After the integrator and the pins, before the first pass."""
        for c in ti.static(self.constraints):
            c.prepare(dt)

    @ti.func
    def relax(self, dt):
        """One pass over every constraint, in order."""
        for c in ti.static(self.constraints):
            c.relax(dt)

    @ti.func
    def worst(self):
        worst = 0.0
        for c in ti.static(self.constraints):
            worst = ti.max(worst, c.worst())
        return worst

    @ti.func
    def finish(self, dt):
        """After the passes: friction, then ``v += (x_projected - x_free) / dt``."""
        x, v = ti.static(self.system.x, self.system.v)
        for c in ti.static(self.constraints):
            c.finish(dt, self.x_start)
        ti.loop_config(serialize=self.system.serial)
        for p in range(self.system.n):
            v[p] += (x[p] - self.x_free[p]) / dt

    @ti.func
    def project_local(self, dt, iterations):
        """Every pass, friction and the velocity fix of particle-local constraints, particle by particle."""
        x, v = ti.static(self.system.x, self.system.v)
        self.prepare(dt)
        ti.loop_config(serialize=self.system.serial)
        for p in range(self.system.n):
            free = x[p]
            for _ in range(iterations):
                for c in ti.static(self.constraints):
                    c.relax_particle(p, dt)
            for c in ti.static(self.constraints):
                c.finish_particle(p, dt, self.x_start)
            v[p] += (x[p] - free) / dt
        self._used[None] = iterations

    @ti.func
    def project_all(self, dt, iterations, tolerance):
        """Every pass, friction and the velocity fix, in one serial kernel (a compiled frame)."""
        if ti.static(self.particle_local):
            self.project_local(dt, iterations)
        else:
            self._project_passes(dt, iterations, tolerance)

    @ti.func
    def _project_passes(self, dt, iterations, tolerance):
        copy(self.system.x, self.x_free, self.system.serial)
        self.prepare(dt)
        used = 0
        for _ in range(iterations):
            self.relax(dt)
            used += 1
            if tolerance > 0:   # (nested: `and` does not short-circuit in a kernel, and worst() is a loop)
                if self.worst() <= tolerance:
                    break
        self._used[None] = used
        self.finish(dt)

    # -- Python-level ----------------------------------------------------------------

    @ti.kernel
    def _fix_velocities(self, x: ti.template(), v: ti.template(), inv_dt: float):
        # v += (x_projected - x_free) / dt
        ti.loop_config(serialize=self.system.serial)
        for p in range(x.shape[0]):
            v[p] += (x[p] - self.x_free[p]) * inv_dt

    def begin_step(self, system, t: float, dt: float) -> None:
        copy_fields(system.x, self.x_start, system.serial)
        for constraint in self.constraints:
            constraint.begin_step(system, t, dt)

    def project(self, system, dt: float) -> None:
        """Every pass from Python, stopping early at the tolerance; then friction and the velocity fix."""
        copy_fields(system.x, self.x_free, system.serial)
        for constraint in self.constraints:
            constraint.prepare_step(system, dt)
        for k in range(self.iterations):
            for constraint in self.constraints:
                constraint.project(system, dt)
            self._iterations_used = k + 1
            if self.tolerance > 0 and self.residual(system) <= self.tolerance:
                break
        for constraint in self.constraints:
            constraint.finish_step(system, dt, self.x_start)
        self._fix_velocities(system.x, system.v, 1.0 / dt)

    def residual(self, system) -> float:
        """The largest violation of any constraint at the current positions [m]."""
        return max((float(c.residual(system)) for c in self.constraints), default=0.0)
