"""The Python API: :class:`Simulation` ties a scene, its system and an integrator."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from . import runtime
from .build import build_arrays
from .collision import Collision
from .constraint import ConstraintSolver
from .integrator import Integrator
from .motion import Kinematics, PinDriver, pin_groups
from .obstacles import obstacles_from_scene
from .plugins import PluginError
from .registry import CONSTRAINTS, INTEGRATORS
from .scene import Scene, SceneError, SceneIssue, load_scene
from .step import CompiledStep, FrameControl, HandPath
from .system import ParticleSystem, is_fused_term
from .wind import Wind

__all__ = ["Simulation", "Diverged"]

_I32_MAX = 2 ** 31 - 1   # (a compiled frame counts its steps to the next check in an i32)
#: the most steps in one launch of a compiled frame: it reports 4 x its steps (+ flags) in an i32
_FRAME_STEPS_MAX = _I32_MAX >> 2


class Diverged(RuntimeError):
    """The simulation blew up: non-finite state or runaway energy.

    Attributes:
        time: simulated time [s] of the check that failed.
        integrator: the integrator's id.
        dt: the step [s].
        reason: what was seen.
    """

    def __init__(self, time: float, integrator: str, dt: float, reason: str):
        self.time, self.integrator, self.dt, self.reason = time, integrator, dt, reason
        super().__init__(
            f"the simulation diverged at t = {time:.4g} s ({reason}) with integrator '{integrator}' "
            f"and dt = {dt:g} s; try a smaller dt (e.g. {dt / 4:g}) or a stable integrator "
            f"such as 'symplectic_euler' or 'verlet'")


class Simulation:
    """A running simulation of one scene.

    Args:
        scene: a ``Scene``, a dict of the same structure, or a YAML file path.
        arch: ``cpu``, ``gpu`` (GPU if any, else CPU with a warning), ``cuda``,
            ``vulkan`` or ``metal``.
        precision: ``f32`` or ``f64``.
        integrator: overrides the scene's integrator (an id, a path, a class).
        fused: compile the step (integrator plan, force terms, constraints, pins) into one
            kernel per step or frame when every part has a fused form; False runs every part
            from Python, launching its own kernels (the slow path, which a plugin with only a
            Python-level ``step`` also takes). Default: :attr:`default_fused`.

    Several simulations can coexist when they share arch and precision; asking
    for another arch or precision resets Taichi and retires the older ones.
    """

    #: the ``fused`` of simulations that do not say (the test suite runs its physics both ways)
    default_fused = True
    #: steps between divergence checks (a reduction kernel, no copy to numpy; in a compiled frame a
    #: serial measurement inside the kernel, which stops the frame after one that finds trouble)
    check_interval = 32
    #: energy growth, relative to the scene's energy scale, that counts as divergence
    energy_growth_limit = 1e4

    def __init__(self, scene: Scene | dict | str | Path, arch: str = "cpu", precision: str = "f32",
                 integrator=None, fused: bool | None = None):
        self.scene = load_scene(scene, precision=precision)
        self.arch, self.precision = arch, precision
        runtime.init(arch, precision)
        self._generation = runtime.generation
        self._registry = INTEGRATORS
        #: run fused parts as one compiled kernel per step or frame (False: every part from Python)
        self.fused = type(self).default_fused if fused is None else bool(fused)
        self._compiled: CompiledStep | None = None
        self._compiled_run: tuple = (None,)   # (the compiled step, its run, its frame_mode)
        #: the state the last :meth:`step` left was measured in the compiled frame and found healthy
        #: (no value not finite, the energy within the limit): :meth:`check_divergence` would find
        #: nothing, so a caller that checks after each call (the runner) may skip it
        self.state_checked = False
        # integrators switched away from, by (class, parameters): each with its compiled step, so
        # switching back neither binds nor compiles again
        self._kept: dict = {}
        self._integrator_key = None
        self._fused_key = None
        with runtime.batch():  # every field of the simulation in one SNode tree
            self.system = ParticleSystem(build_arrays(self.scene), self.scene.gravity, self.scene.drag)
            #: the scene's :class:`~sandbox.obstacles.Obstacle` objects (``pose_at(t)`` gives each pose)
            self.obstacles = obstacles_from_scene(self.scene)
            groups = pin_groups(self.system.arrays)
            paths = [path for _, path in groups] + [o.path for o in self.obstacles if o.moving]
            self.system.kinematics = Kinematics(paths, self.system.dtype)
            self._pins = PinDriver(self.system, groups, self.system.kinematics)
            self._hand = HandPath(self.system.dtype)   # a dragged particle's path, for the compiled step
            self._frame_control = FrameControl(self.system.dtype)
            self.solver = self._build_solver()
            #: the scene's wind, a ForceTerm (disabled when the scene has none; the viewer can switch it on)
            self.wind = Wind(self.scene.wind)
            self.system.force_terms.append(self.wind)
            if integrator is None:
                self._install(self.scene.integrator.name, self.scene.integrator.params, from_scene=True)
            else:
                self._install(integrator, {})
        self.dt = self.scene.dt
        self.steps = 0
        #: the last :class:`Diverged`, until :meth:`reset` (a diverged simulation refuses to step)
        self.diverged: Diverged | None = None
        self._energy_scale = self._energy_scale_of(self.system)
        # moving air can bring the cloth up to its speed (and gusts beyond)
        air = self.wind.speed * (1.0 + self.wind.gust) if self.scene.wind is not None else 0.0
        self._energy_scale += 0.5 * float(self.system.arrays.masses.sum()) * air * air

    # -- integrators ----------------------------------------------------------

    def _install(self, spec, params: dict, from_scene: bool = False):
        key = None
        if isinstance(spec, Integrator):  # an instance, configured by the caller
            instance = spec
        else:
            try:
                cls = self._registry.get(spec)
                key = (cls, repr(sorted(params.items())))
                if key == self._integrator_key:   # the one running: it forgets its history, nothing else
                    self.integrator.reset()
                    return
                kept = self._kept.pop(key, None)
                instance = kept[0] if kept else cls(**params)
            except PluginError as exc:
                if from_scene:
                    raise SceneError([SceneIssue("integrator", str(exc))]) from None
                raise
            except TypeError as exc:
                if from_scene:
                    raise SceneError([SceneIssue("integrator", f"bad parameters for '{spec}': {exc}")]) from None
                raise TypeError(f"bad parameters for integrator '{spec}': {exc}") from None
        if self._integrator_key is not None:   # keep the one switched away from, compiled
            self._kept[self._integrator_key] = (self.integrator, self._compiled, self._compiled_key)
        if key is not None and kept:
            instance.reset()   # (its history is of an earlier part of the run)
            self._compiled, self._compiled_key = kept[1], kept[2]
        else:
            with runtime.batch():
                instance.bind(self.system)
            self._compiled = self._compiled_key = None
        self.integrator, self._integrator_key = instance, key

    def _build_solver(self) -> ConstraintSolver:
        instances = []
        for k, spec in enumerate(self.scene.constraints):
            try:
                instances.append(CONSTRAINTS.get(spec.type)(**spec.params))
            except (PluginError, TypeError, ValueError) as exc:
                raise SceneError([SceneIssue(f"constraints[{k}]", f"cannot use '{spec.type}': {exc}")]) from None
        if self.obstacles:  # collisions come last, so no particle ends a step inside an obstacle
            instances.append(Collision(self.obstacles))
        relax = self.scene.relaxation
        solver = ConstraintSolver(instances, relax.iterations, relax.tolerance, relax.method, relax.omega)
        try:
            solver.bind(self.system)
        except ValueError as exc:
            raise SceneError([SceneIssue("constraints", str(exc))]) from None
        return solver

    def _integrator_state(self) -> tuple:
        """The integrator with its compiled step, for :meth:`_put_back` (a hot reload's undo)."""
        return self.integrator, self._compiled, self._compiled_key, self._integrator_key

    def _put_back(self, state: tuple) -> None:
        """Make ``state`` (from :meth:`_integrator_state`) the integrator again; the one installed
        since is dropped, not kept."""
        self.integrator, self._compiled, self._compiled_key, self._integrator_key = state
        if self._integrator_key is not None:
            self._kept.pop(self._integrator_key, None)

    def set_integrator(self, spec, **params) -> None:
        """Switch the integrator mid-run; positions, velocities and time are kept.

        The first switch to an integrator compiles the simulation's step for it (about a second
        with a warm offline cache, see ``benchmarks/switch_rate.py``); a switch back to one used
        before in this simulation, with the same parameters, reuses its compiled step.
        """
        self._check_alive()
        self._install(spec, params)

    @property
    def dt(self) -> float:
        """The step [s]; a positive finite number (checked on assignment)."""
        return self._dt

    @dt.setter
    def dt(self, value) -> None:
        if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
            raise TypeError(f"dt must be a number of seconds, got {value!r}")
        if not math.isfinite(value) or value <= 0:
            raise ValueError(f"dt must be a positive finite number of seconds, got {value!r}")
        self._dt = float(value)

    @property
    def integrator_name(self) -> str:
        return self.integrator.name or type(self.integrator).__name__

    # -- stepping -------------------------------------------------------------

    @property
    def time(self) -> float:
        """Simulated time [s]."""
        return self.system.time

    @property
    def runs_fused(self) -> bool:
        """True if steps run as compiled kernels: ``fused`` is on and every part has a fused form."""
        return (self.fused and self.integrator.fused and self.solver.fused
                and all(is_fused_term(term) for term in self.system.force_terms))

    def step(self, n: int = 1, drag=None) -> None:
        """Advance ``n`` steps of ``self.dt``.

        Each step: moving pins and obstacles take their pose, the integrator
        steps, pins are placed on their path, then the constraints are
        projected and the velocities fixed (see :mod:`sandbox.constraint`).

        Args:
            drag: ``(particle, start, goal)``: move a held particle (``inv_mass``
                0) kinematically from ``start`` to ``goal`` [m] over these steps,
                placing it after each one, with the matching velocity (the
                viewer's mouse).
        """
        self._check_alive()
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)):
            raise TypeError(f"step() takes a whole number of steps, got {n!r}")
        if n < 0:
            raise ValueError(f"step() takes a non-negative number of steps, got {n}")
        n = int(n)
        self.state_checked = False
        if self.diverged is not None:
            raise Diverged(self.diverged.time, self.diverged.integrator, self.diverged.dt,
                           f"{self.diverged.reason}; reset() before stepping again")
        # (runs_fused reads attributes of Taichi data-oriented objects, ~1 us each: asked again only
        # when what decides it changes. The objects themselves, not their ids, which can be reused)
        key = (self.fused, self.integrator, *self.system.force_terms)
        if key != self._fused_key:
            self._fused_key, self._runs_fused = key, self.runs_fused
        if self._runs_fused:
            self._step_fused(n, drag)
        else:
            for k in range(n):
                self._step_python(drag, k, n)
                self.steps += 1
                if self.steps % self.check_interval == 0:
                    self.check_divergence()

    def _step_fused(self, n: int, drag) -> None:
        key = self._fused_key[1:]   # (the integrator and the force terms, as step() found them)
        if self._compiled is None or self._compiled_key != key:
            self._compiled, self._compiled_key = CompiledStep(self), key
        if self._compiled_run[0] is not self._compiled:   # (its attributes cost ~1 us a read: read once)
            self._compiled_run = (self._compiled, self._compiled.run, self._compiled.frame_mode)
        (_, run, frame_mode), system, dt, done = self._compiled_run, self.system, float(self.dt), 0
        healthy = False
        while done < n:
            interval = min(self.check_interval, _I32_MAX)
            due = interval - self.steps % interval   # the steps to the next divergence check
            t = system.time
            if frame_mode:   # the checks run in the kernel, which stops after one that fails
                ran, alarm, healthy = run(min(n - done, _FRAME_STEPS_MAX), t, dt, drag, done, n,
                                          (due, interval, self.energy_growth_limit * self._energy_scale))
            else:   # chunks end on the checks, as they do step by step
                ran, _, _ = run(min(n - done, due), t, dt, drag, done, n)
                alarm = ran == due
            for _ in range(ran):   # (step by step: the same rounding as the Python path's clock)
                t += dt
            system.time = t
            self.steps += ran
            done += ran
            if alarm:   # (in frame mode the host's own measurement says why, or finds it within the limit)
                self.check_divergence()
        self.state_checked = healthy and done == n

    def _step_python(self, drag, k: int, n: int) -> None:
        system, dt = self.system, float(self.dt)
        pins, solver = self._pins, self.solver
        t = system.time
        if len(system.kinematics):
            system.kinematics.upload(t, dt)
        if pins:
            pins._drive(dt)
        if solver:
            solver.begin_step(system, t, dt)
        self.integrator.step(system, dt)
        if pins:
            pins._place(dt)
        if solver:   # with the integrator's position step (dt, or BDF2's 2 dt / 3)
            solver.project(system, self.integrator.position_step_value(dt))
        if drag is not None:
            p, start, goal = drag
            start, goal = np.asarray(start, dtype=np.float64), np.asarray(goal, dtype=np.float64)
            system.set_particle(int(p), start + (goal - start) * ((k + 1) / n), (goal - start) / (n * dt))
        system.time += dt

    @property
    def constraint_residual(self) -> float:
        """The largest constraint violation at the current positions [m] (0 without constraints).

        Distance constraints report ``max ||d| - l0|`` (or the excess over the
        stretch limit), obstacles the deepest penetration of their margin. A
        reduction on the device, run when read.
        """
        self._check_alive()
        return self.solver.residual(self.system)

    @property
    def constraint_iterations(self) -> int:
        """Relaxation passes run in the last step (fewer than ``iterations`` when the tolerance was met)."""
        return self.solver.iterations_used

    def check_divergence(self) -> None:
        """Raise :class:`Diverged` if the state is not finite or the energy ran away."""
        system = self.system
        reason = None
        finite, energy = system.health()
        if not finite:
            reason = "positions or velocities are no longer finite"
        elif energy > self.energy_growth_limit * self._energy_scale:
            reason = (f"kinetic + spring energy {energy:.3g} J exceeds "
                      f"{self.energy_growth_limit:g} x the scene's energy scale {self._energy_scale:.3g} J")
        if reason:
            self.diverged = Diverged(system.time, self.integrator_name, float(self.dt), reason)
            raise self.diverged

    @staticmethod
    def _energy_scale_of(system) -> float:
        # initial kinetic + spring energy, plus what gravity can release over the scene's extent;
        # at least the kinetic energy of everything moving at 1 m/s, so that a scene starting
        # at rest without gravity may still be pushed around (limit x 1e4: ~100 m/s)
        arrays = system.arrays
        e = system.initial_energy()
        extent = float(np.ptp(arrays.positions, axis=0).max()) + 1.0
        g = float(np.linalg.norm(system.gravity))
        mass = float(arrays.masses.sum())
        return max(e["kinetic"] + e["spring"] + mass * g * extent, 0.5 * mass * 1.0 ** 2)

    def reset(self) -> None:
        """Back to the scene's initial state and time 0; the integrator is kept."""
        self._check_alive()
        self.system.reset()   # (mends torn springs)
        self.solver.reset()   # (and torn constraint pairs)
        self.steps = 0
        self.diverged = None
        self.state_checked = False
        self.integrator.reset()

    # -- reading state --------------------------------------------------------

    def positions(self) -> np.ndarray:
        """Positions [m], an N×3 float64 copy."""
        self._check_alive()
        return self.system.x.to_numpy().astype(np.float64)

    def velocities(self) -> np.ndarray:
        """Velocities [m/s], an N×3 float64 copy."""
        self._check_alive()
        return self.system.v.to_numpy().astype(np.float64)

    def energy(self) -> dict[str, float]:
        """``kinetic``, ``gravity``, ``spring`` and ``total`` energy [J]."""
        self._check_alive()
        return self.system.energy()

    def momentum(self) -> np.ndarray:
        """Total linear momentum [kg m/s] (3-vector)."""
        self._check_alive()
        return self.system.momentum()

    def _check_alive(self):
        if self._generation != runtime.generation:
            raise RuntimeError("this Simulation's Taichi fields are gone: Taichi was re-initialised for "
                               f"another arch or precision (now {runtime.current()}); create it again")

