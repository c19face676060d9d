"""The scene runner: frames of substeps, handed to a viewer backend.

One loop drives the window, the video file and the null backend alike; the
runner never asks which one it has. Per frame it shows the current state,
then advances ``round(1 / (fps dt))`` substeps of the scene's ``dt`` (or one
step every ``round(fps dt)`` frames when a step is longer than a frame), so
simulated time runs at the scene's rate whatever the display does; with a
``dt`` from :func:`frame_dt` the frames fall at exactly ``k / fps``. A machine
that cannot keep up makes the viewer say so (:attr:`Runner.behind`) instead of
silently slowing time down.

An **adaptive** runner (``cloth-sandbox view`` without ``--fps``) keeps to the
wall clock instead: each frame advances the whole steps of ``dt`` that the
time since the last frame asks for, the remainder carried to the next (the
fixed-step accumulator of Gaffer on Games' "Fix Your Timestep!"). A display
that draws 13 frames a second then shows each one about 1/13 s later in
simulated time, the physics still at the scene's ``dt``; a frame longer than
:data:`CATCH_UP_LIMIT` (a compilation) is not caught up.

A backend is any object with the methods of :class:`Backend` (the window,
the video file and the null backend).
"""

from __future__ import annotations

import math
import time
from collections import deque
from typing import Protocol, runtime_checkable

import taichi as ti

from .interaction import Interaction
from .simulation import Diverged, Simulation

__all__ = ["Runner", "Backend", "substeps_per_frame", "frame_dt", "CATCH_UP_LIMIT"]

#: an adaptive runner catches up at most this much wall-clock time [s] in one frame
CATCH_UP_LIMIT = 0.25


@runtime_checkable
class Backend(Protocol):
    """Where a :class:`Runner`'s frames go: the viewer backend protocol."""

    def open(self, runner: "Runner") -> None:
        """Called once before the first frame."""

    def is_open(self) -> bool:
        """False ends the run (the user closed the window, the video has its frames)."""

    def show(self, runner: "Runner") -> None:
        """Present the current state: draw and handle input, or encode a frame."""

    def diverged(self, runner: "Runner", error) -> bool:
        """The step raised :class:`~sandbox.Diverged`; the last finite state is restored and the runner
        paused. Return True to carry on (a window shows the message), False to end the run with it."""

    def close(self, runner: "Runner", completed: bool) -> None:
        """Called once at the end; ``completed`` is False after an error or an interrupt (a video
        backend then discards its partial file)."""


def substeps_per_frame(fps: float, dt: float, frame: int | None = None) -> int:
    """Steps of ``dt`` before ``frame``: ``round(1 / (fps dt))``, at least one.

    A ``dt`` of ``m = round(fps dt) >= 2`` frames is one step on every m-th frame and none on the
    others (with ``frame`` None: 1, the steps of a frame that has one).
    """
    frames_per_step = round(fps * dt)
    if frames_per_step >= 2:
        return 1 if frame is None or frame % frames_per_step == 0 else 0
    return max(1, round(1.0 / (fps * dt)))


def frame_dt(fps: float, dt: float) -> float:
    """The step nearest ``dt`` with frames at exactly ``k / fps``: ``1 / (fps n)`` for ``n`` substeps
    per frame, or ``m / fps`` for one step every ``m`` frames (see :func:`substeps_per_frame`)."""
    frames_per_step = round(fps * dt)
    if frames_per_step >= 2:
        return frames_per_step / fps
    return 1.0 / (fps * substeps_per_frame(fps, dt))


class Runner:
    """Run a :class:`~sandbox.Simulation` frame by frame into a backend.

    Args:
        simulation: what to run.
        backend: where frames go (a :class:`Backend`).
        fps: frames per second of the display or video.
        frames: stop after showing this many frames; None runs until the
            backend closes.
        adaptive: advance each frame by the wall-clock time since the last one (in whole
            steps of ``dt``) instead of ``1 / fps``: real time on any display.

    Attributes:
        paused: no substeps are taken while True (frames are still shown).
        frame: frames shown so far.
        error: the last :class:`~sandbox.Diverged`, until the next reset.
        interaction: grab, drag and pin particles (:mod:`sandbox.interaction`).
    """

    def __init__(self, simulation: Simulation, backend, fps: float = 60.0, frames: int | None = None,
                 adaptive: bool = False):
        self.simulation = simulation
        if not isinstance(backend, Backend):
            missing = [m for m in ("open", "is_open", "show", "diverged", "close") if not hasattr(backend, m)]
            raise TypeError(f"{type(backend).__name__} is not a viewer backend: it lacks {', '.join(missing)}")
        self.backend = backend
        self.fps = float(fps)
        self.adaptive = adaptive
        #: substeps the last frame advanced
        self.last_substeps = 0
        self._wall: float | None = None  # (adaptive) when the last frame's substeps were counted
        self._owed = 0.0                 # (adaptive) wall-clock time not yet simulated [s]
        self.frames = frames
        self.frame = 0
        self.paused = False
        self.error: Diverged | None = None
        self.interaction = Interaction(simulation)
        self._step_requested = False
        self._pace: deque[tuple[float, float]] = deque()  # (wall clock, simulated time) while running
        system = simulation.system
        self._safe_x = ti.Vector.field(3, system.dtype, system.n)
        self._safe_v = ti.Vector.field(3, system.dtype, system.n)
        self._save()

    # -- the loop -----------------------------------------------------------------

    @property
    def substeps(self) -> int:
        """Substeps of a frame of ``1 / fps`` at the current ``dt`` (what a single step advances)."""
        return substeps_per_frame(self.fps, self.simulation.dt)

    def run(self) -> None:
        """Show and advance frames until done or the backend closes.

        Raises:
            Diverged: if the simulation blew up and the backend did not take it.
        """
        backend = self.backend
        completed = False
        try:
            backend.open(self)
            while backend.is_open():
                backend.show(self)
                self.frame += 1
                if self.frames is not None and self.frame >= self.frames:
                    break
                self.advance()
            completed = True
        finally:
            backend.close(self, completed)

    def advance(self) -> None:
        """One frame's substeps (none while paused, unless a single step was requested)."""
        if self.paused and not self._step_requested:
            self._pace.clear()
            self._wall, self._owed = None, 0.0
            self.interaction.hold_paused()  # a particle dragged while paused follows the mouse
            return
        single, self._step_requested = self._step_requested, False
        try:
            if self.adaptive and not single:
                substeps = self._due_substeps()
            else:
                substeps = substeps_per_frame(self.fps, self.simulation.dt, self.frame)
            self.last_substeps = substeps
            if substeps:
                self.interaction.step_frame(substeps)
                if not self.simulation.state_checked:   # (the compiled frame measured it: nothing to launch)
                    self.simulation.check_divergence()
        except Diverged as error:
            self._restore()
            self.paused, self.error = True, error
            if not self.backend.diverged(self, error):
                raise
            return
        self._save()
        now = time.perf_counter()
        if self._wall is not None and now - self._wall > CATCH_UP_LIMIT:
            self._wall = now  # the step compiled (a new integrator): that time is not owed
        self._pace.append((now, self.simulation.time))
        while len(self._pace) > 2 and self._pace[-1][0] - self._pace[0][0] > 1.0:
            self._pace.popleft()

    def _due_substeps(self) -> int:
        """(adaptive) The whole steps of ``dt`` in the wall-clock time since the last frame, plus what
        the frames before left over; one frame of ``1 / fps`` after a start, a pause or a reset."""
        now = time.perf_counter()
        elapsed = 1.0 / self.fps if self._wall is None else min(now - self._wall, CATCH_UP_LIMIT)
        self._wall = now
        dt = self.simulation.dt
        self._owed += elapsed
        steps = math.floor(self._owed / dt + 1e-6)  # (a frame of exactly k steps is k steps)
        self._owed -= steps * dt
        return steps

    # -- the last finite state ------------------------------------------------------

    def _save(self):
        system = self.simulation.system
        system.copy_state(system.x, system.v, self._safe_x, self._safe_v)
        self._safe_time, self._safe_steps = system.time, self.simulation.steps

    def _restore(self):
        sim = self.simulation
        sim.system.copy_state(self._safe_x, self._safe_v, sim.system.x, sim.system.v)
        sim.system.time, sim.steps = self._safe_time, self._safe_steps
        sim.diverged = None  # back on the last finite state
        self.interaction.release()
        sim.integrator.reset()

    # -- controls -----------------------------------------------------------------

    def toggle_pause(self) -> None:
        self.paused = not self.paused

    def request_step(self) -> None:
        """Advance exactly one frame at the next :meth:`advance`, then stay paused."""
        self.paused = True
        self._step_requested = True

    def reset(self) -> None:
        """Back to the scene's initial state and time 0."""
        self.simulation.reset()
        self.interaction.reset()
        self.error = None
        self._pace.clear()
        self._wall, self._owed = None, 0.0
        self._save()

    def set_integrator(self, spec) -> None:
        """Switch the integrator live; the cloth keeps moving."""
        self.simulation.set_integrator(spec)

    def set_dt(self, dt: float) -> None:
        """Change the step [s] to the nearest that puts frames at exactly k / fps; substeps follow."""
        self.simulation.dt = frame_dt(self.fps, float(dt))

    # -- pace -----------------------------------------------------------------------

    @property
    def realtime_ratio(self) -> float | None:
        """Simulated seconds per wall-clock second over the last second of running, or None."""
        if len(self._pace) < 2 or self._pace[-1][0] - self._pace[0][0] < 0.25:
            return None
        (w0, t0), (w1, t1) = self._pace[0], self._pace[-1]
        return (t1 - t0) / (w1 - w0)

    @property
    def behind(self) -> bool:
        """True if simulated time runs noticeably slower than real time."""
        ratio = self.realtime_ratio
        return ratio is not None and ratio < 0.9
