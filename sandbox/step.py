"""The compiled step: one kernel per step, or per frame, assembled from the plugins' parts.

A :class:`~sandbox.Simulation` whose integrator has a plan, whose force terms
are fused and whose constraints are fused (every built-in) runs through a
:class:`CompiledStep`. Its kernels inline, at compile time (``ti.static`` over
the plugin lists), the step recipe of :mod:`sandbox.constraint`:

1. the kinematic poses of the step (row ``k`` and ``k + 1`` of a table the
   host computes once per launch, :class:`~sandbox.motion.Kinematics`);
2. pins to ``x(t)`` with the velocity of their path;
3. the solver remembers the positions, each constraint starts its step;
4. the integrator's plan (its :class:`~sandbox.Evaluate` stages expand into
   the system's force loops: springs, gravity, drag and every force term);
5. pins exactly to ``x(t + dt)``;
6. each constraint prepares, relaxation passes, friction and the velocity fix;
7. a dragged particle to its place on the hand's path.

**Frame mode** (the CPU, systems up to
:data:`~sandbox.system.SERIAL_FORCE_PARTICLES`): the loop over a frame's
substeps is inside the kernel and everything runs serially, so a frame of ten
substeps is one launch, divergence checks included (a measurement every
``Simulation.check_interval`` steps, counted across calls; the kernel stops
after one that finds trouble and the host's measurement says why). **Step
mode** (GPUs and large systems): the loops are parallel, so a step is one
launch, plus one per relaxation pass and one to finish when there are
constraints: all passes in that launch (unrolled at compile time, up to
:data:`UNROLLED_PASSES` without a tolerance), else one launch per pass (a
parallel loop cannot be nested in a runtime loop).

The integrator and the constraints know nothing of each other or of the
force terms: each contributes ``ti.func`` s, and this module only orders them.
"""


import taichi as ti

from .kernels import Launch, copy

__all__ = ["CompiledStep", "FrameControl", "HandPath", "UNROLLED_PASSES"]

#: in step mode, up to this many relaxation passes (without a tolerance) run in the step's second launch
UNROLLED_PASSES = 16


@ti.data_oriented
class CompiledStep:
    """The kernels of one simulation's step for its current integrator and plugins.

    Args:
        simulation: the :class:`~sandbox.Simulation`; its integrator, force terms and
            constraints must all be fused (see ``Simulation.fused``).
    """

    def __init__(self, simulation):
        self.system = simulation.system
        self.integrator = simulation.integrator
        self.solver = simulation.solver
        self.pins = simulation._pins
        self.kinematics = simulation.system.kinematics
        self.hand = simulation._hand
        self.control = simulation._frame_control
        #: the substep loop inside the kernel (serial), or one launch per step (parallel)
        self.frame_mode = self.system.serial_forces
        self.has_constraints = bool(self.solver)
        # what run() reads, in a plain object, and the kernels it launches, past Taichi's Python path
        # (both cost microseconds a call on this data-oriented object: see sandbox.kernels, rule 10)
        self._driver = _Driver(self)

    # -- the parts, in order ------------------------------------------------------------

    @ti.func
    def _integrate(self, poses: ti.template(), k, t, dt):
        if ti.static(len(self.kinematics) > 0):
            self.kinematics.load(poses, k)
        if ti.static(bool(self.pins)):
            self.pins.drive(dt)
        if ti.static(self.has_constraints):
            self.solver.start(dt)
        self.integrator.advance(dt, t)
        if ti.static(bool(self.pins)):
            self.pins.place(dt)

    @ti.func
    def _place_hand(self, k, dt):
        self.hand.place(self.system.x, self.system.v, k, dt)

    # -- frame mode ---------------------------------------------------------------------

    @ti.kernel
    def _frame(self, poses: ti.types.ndarray(), steps: ti.i32, t0: float, dt: float, check: ti.i32):
        # (few arguments: each adds microseconds to the launch; the hand's path and the settings that
        # seldom change are in fields, HandPath and FrameControl; no return value: one costs ~8 us)
        self._substeps(poses, steps, t0, dt, check)

    @ti.kernel
    def _frame_still(self, steps: ti.i32, t0: float, dt: float, check: ti.i32):
        # nothing on a path (no moving pins or obstacles): no poses, whose ndarray argument alone costs
        # ~7 us a launch (~26 through Taichi's Python path; 2-core VM, a launch of 0 steps 9 us without it)
        self._substeps(None, steps, t0, dt, check)

    @ti.func
    def _substeps(self, poses: ti.template(), steps, t0, dt, check):
        # the divergence checks too: after step `check` (from 1) and every `every` steps from there, the
        # state's health; the loop stops after a check that finds a value not finite or the energy
        # past the limit. Then, unless it stopped, the health of the state it leaves (what the runner
        # asks after each frame: Simulation.state_checked). The control's outcome is 4 x the steps
        # done, + 2 if a check stopped them, + 1 if the state left may have diverged.
        control = self.control
        iterations, every = control.counts[0], control.counts[1]
        tolerance, limit = control.values[0], control.values[1]
        done, due, unhealthy = 2 * steps, check, 0
        ti.loop_config(serialize=True)
        for k in range(steps):
            if done == 2 * steps:   # (not stopped; a flag rather than a break: it came out quicker to compile)
                self._integrate(poses, k, t0 + k * dt, dt)
                if ti.static(self.has_constraints):   # (with the integrator's position step, see Integrator)
                    self.solver.project_all(self.integrator.position_step(dt), iterations, tolerance)
                self._place_hand(k, dt)
                if k + 1 == due or k + 1 == steps:   # (one measurement in the code: it is long)
                    bad = self.system.may_have_diverged(limit)
                    if k + 1 == due:
                        due += every
                        if bad:
                            done = 2 * (k + 1) + 1
                    if k + 1 == steps:
                        unhealthy = bad
        control.counts[2] = 2 * done + unhealthy

    # -- step mode ----------------------------------------------------------------------

    @ti.kernel
    def _step(self, poses: ti.types.ndarray(), k: ti.i32, t: float, dt: float):
        self._integrate(poses, k, t, dt)
        if ti.static(self.has_constraints and not self.solver.particle_local):
            copy(self.system.x, self.solver.x_free, self.system.serial)
            self.solver.prepare(self.integrator.position_step(dt))
        if ti.static(not self.has_constraints):
            self._place_hand(k, dt)

    @ti.kernel
    def _pass(self, dt: float):
        self.solver.relax(self.integrator.position_step(dt))

    @ti.kernel
    def _passes_finish(self, dt: float, passes: ti.template(), k: ti.i32):
        # every pass in one launch (unrolled: a parallel loop cannot sit in a runtime loop of passes)
        h = self.integrator.position_step(dt)
        for _ in ti.static(range(passes)):
            self.solver.relax(h)
        self.solver.finish(h)
        self._place_hand(k, dt)

    @ti.kernel
    def _local(self, dt: float, iterations: ti.i32, k: ti.i32):
        # particle-local constraints: each particle's passes, friction and velocity fix in one loop
        self.solver.project_local(self.integrator.position_step(dt), iterations)
        self._place_hand(k, dt)

    @ti.kernel
    def _finish(self, dt: float, k: ti.i32):
        self.solver.finish(self.integrator.position_step(dt))
        self._place_hand(k, dt)

    # -- driving ------------------------------------------------------------------------

    def run(self, steps: int, t0: float, dt: float, drag=None, k0: int = 0, n_drag: int = 1,
            check: tuple = (1 << 30, 1 << 30, float("inf"))) -> tuple[int, bool, bool]:
        """Advance ``steps`` steps of ``dt`` from time ``t0`` (the caller keeps the clock).

        Args:
            drag: ``(particle, start, goal)``: the particle is placed at
                ``start + (goal - start) (k0 + k + 1) / n_drag`` after step ``k``.
            check: ``(first, every, limit)``: in frame mode the kernel measures the state after step
                ``first`` (counting from 1) and every ``every`` steps from there, and stops after a
                measurement that finds a value not finite or kinetic + spring energy over ``limit`` [J].

        Returns:
            ``(steps done, whether a measurement stopped them, whether the state left was measured and
            found healthy)``: in frame mode the kernel measures the state it leaves too, unless a
            measurement stopped it; step mode measures nothing.
        """
        return self._driver.run(steps, t0, dt, drag, k0, n_drag, check)


class _Driver:
    """:meth:`CompiledStep.run`, on what it reads of the step, kept here once."""

    def __init__(self, step: CompiledStep):
        self.system, self.solver = step.system, step.solver if step.has_constraints else None
        self.set_hand, self.set_control, self.control, self.kinematics = (step.hand.set, step.control.set, step.control,
                                                                          step.kinematics)
        self.frame_mode, self.moving = step.frame_mode, len(step.kinematics) > 0
        self.frame, self.frame_still = Launch(step, "_frame"), Launch(step, "_frame_still")
        self.step, self.local = Launch(step, "_step"), Launch(step, "_local")
        self.relax, self.finish = Launch(step, "_pass"), Launch(step, "_finish")
        self.passes_finish = step._passes_finish   # (its passes are a template: Taichi's path)

    def run(self, steps: int, t0: float, dt: float, drag, k0: int, n_drag: int,
            check: tuple) -> tuple[int, bool, bool]:
        """``steps`` steps (frame mode: up to a divergence check that finds trouble); the steps run,
        whether a check fell due and found trouble, and whether the state left was found healthy
        (frame mode only: step mode leaves that to the host)."""
        self.set_hand(drag, k0, n_drag)
        solver = self.solver
        if self.frame_mode:
            first, every, limit = check
            if solver is not None:
                self.set_control(solver.iterations, every, solver.tolerance, limit)
            else:
                self.set_control(0, every, 0.0, limit)
            if self.moving:
                self.frame(self.kinematics.table(t0, dt, steps), steps, t0, dt, first)
            else:
                self.frame_still(steps, t0, dt, first)
            if solver is not None:
                solver._iterations_used = None  # counted in the kernel; read when asked
            outcome = self.control.counts[2]   # (~13 us a read; the host's own check costs several times that)
            return outcome >> 2, bool(outcome & 2), not outcome & 1
        poses = self.kinematics.table(t0, dt, steps)
        for k in range(steps):
            self.step(poses, k, t0 + k * dt, dt)
            if solver is not None and solver.particle_local:
                self.local(dt, solver.iterations, k)
                solver._iterations_used = solver.iterations
            elif solver is not None and solver.tolerance <= 0 and solver.iterations <= UNROLLED_PASSES:
                self.passes_finish(dt, solver.iterations, k)
                solver._iterations_used = solver.iterations
            elif solver is not None:
                used = 0
                for _ in range(solver.iterations):
                    self.relax(dt)
                    used += 1
                    if solver.tolerance > 0 and solver.residual(self.system) <= solver.tolerance:
                        break
                solver._iterations_used = used
                self.finish(dt, k)
        return steps, False, False


@ti.data_oriented
class HandPath:
    """Where a held particle goes during one ``Simulation.step`` call, in fields: a compiled step's
    kernels then take no arguments for it (each argument adds microseconds to a launch), and the
    fields are written only while a particle is dragged, and once when it is let go.

    After step ``k`` of the call the particle is at ``start + (goal - start) (k0 + k + 1) / n``
    with the velocity ``(goal - start) / (n dt)``.

    Args:
        dtype: the simulation's float type. Allocate inside the simulation's ``runtime.batch()``.
    """

    def __init__(self, dtype):
        # the held particle + 1 (0, as Taichi allocates it: none), k0, n; the start and the goal
        self.index = ti.field(ti.i32, 3)
        self.points = ti.Vector.field(3, dtype, 2)
        self._held = False   # what the fields say, known on the host (no write while nothing is held)

    def set(self, drag, k0: int, n: int) -> None:
        """``drag``: ``(particle, start, goal)`` or None (nothing held)."""
        if drag is None:
            if self._held:
                self._write(-1, 0, 1, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
                self._held = False
            return
        particle, start, goal = drag
        self._write(int(particle), int(k0), int(n), *(float(c) for c in start), *(float(c) for c in goal))
        self._held = True

    @ti.kernel
    def _write(self, particle: ti.i32, k0: ti.i32, n: ti.i32, sx: float, sy: float, sz: float,
               gx: float, gy: float, gz: float):
        # (the points as scalars: see sandbox.kernels, rule 1)
        self.index[0], self.index[1], self.index[2] = particle + 1, k0, n
        self.points[0] = ti.Vector([sx, sy, sz])
        self.points[1] = ti.Vector([gx, gy, gz])

    @ti.func
    def place(self, x: ti.template(), v: ti.template(), k, dt):
        """After step ``k`` of the call: the held particle on the straight line to the goal."""
        p = self.index[0] - 1
        if p >= 0:
            n = self.index[2]
            start, goal = self.points[0], self.points[1]
            x[p] = start + (goal - start) * ((self.index[1] + k + 1) / n)
            v[p] = (goal - start) * (1.0 / (n * dt))


@ti.data_oriented
class FrameControl:
    """What a compiled frame reads that seldom changes, in fields (each kernel argument adds
    microseconds to a launch): the relaxation's passes and tolerance, the steps between divergence
    checks and the energy limit [J], written only when one of them changes; and the frame's outcome
    (``counts[2]``: 4 x the steps done, + 2 if a divergence check stopped them, + 1 if the state they
    left may have diverged).

    Args:
        dtype: the simulation's float type. Allocate inside the simulation's ``runtime.batch()``.
    """

    def __init__(self, dtype):
        self.counts = ti.field(ti.i32, 3)   # relaxation passes, steps between checks; the outcome
        self.values = ti.field(dtype, 2)    # tolerance [m], energy limit [J]
        self._written = None

    def set(self, iterations: int, every: int, tolerance: float, limit: float) -> None:
        settings = (int(iterations), int(every), float(tolerance), float(limit))
        if settings != self._written:
            self._write(*settings)
            self._written = settings

    @ti.kernel
    def _write(self, iterations: ti.i32, every: ti.i32, tolerance: float, limit: float):
        self.counts[0], self.counts[1] = iterations, every
        self.values[0], self.values[1] = tolerance, limit
