"""Changing a running simulation from outside: grab, drag and pin particles, scale springs.

This is the simulation side of the viewer's mouse; it knows rays and target
points, not windows. Everything per particle runs in kernels.

Dragging is kinematic: the grabbed particle is held like a pin
(``inv_mass = 0``) and, after every substep of a frame, placed on the straight
line from where it was to the mouse's target, with the matching velocity. So
the cloth sees a smooth motion spread over the substeps instead of a jump per
frame, dampers see the hand's true velocity, Verlet's history stays consistent,
and on release the particle keeps the velocity it was thrown with.
"""

import numpy as np
import taichi as ti

__all__ = ["Interaction"]


@ti.data_oriented
class Interaction:
    """Grab, drag and pin particles of one :class:`~sandbox.Simulation`.

    Args:
        simulation: the simulation to act on.
        follow: fraction of the way to the mouse's target the grabbed particle
            covers per frame (1 = at once); a little lag smooths a jittery mouse.

    Attributes:
        grabbed: index of the particle being dragged, or None.
        target: where the grabbed particle is being dragged [m].
        ks_scale, kd_scale: factors on every spring's scene stiffness and damping.
    """

    def __init__(self, simulation, follow: float = 0.6):
        self.simulation = simulation
        system = simulation.system
        self.follow = follow
        self.grabbed: int | None = None
        self.target: np.ndarray | None = None
        self._held_from: np.ndarray | None = None
        self._restore_inv_mass = 0.0
        self.ks_scale = 1.0
        self.kd_scale = 1.0
        self._score = ti.field(ti.f32, system.n)
        self._best_score = ti.field(ti.f32, ())
        self._best_index = ti.field(ti.i32, ())

    # -- picking ----------------------------------------------------------------

    @ti.kernel
    def _score_ray(self, x: ti.template(), origin: ti.types.vector(3, ti.f32),
                   direction: ti.types.vector(3, ti.f32)):
        self._best_score[None] = 1e30
        self._best_index[None] = -1
        for p in x:
            rel = ti.cast(x[p], ti.f32) - origin
            depth = rel.dot(direction)
            score = ti.f32(1e30)
            if depth > 0:
                # angle between the ray and the particle, seen from the eye, plus a
                # tiny depth term so the nearer of two overlapping particles wins
                score = (rel - depth * direction).norm() / depth + 1e-4 * depth
            self._score[p] = score
            ti.atomic_min(self._best_score[None], score)

    @ti.kernel
    def _argmin(self) -> ti.i32:
        for p in self._score:
            if self._score[p] == self._best_score[None]:
                ti.atomic_max(self._best_index[None], p)
        return self._best_index[None]

    def pick(self, origin, direction, max_angle: float = 0.04) -> int | None:
        """The particle nearest to the ray ``origin + s * direction`` (``s > 0``).

        Args:
            origin, direction: the ray [m]; ``direction`` need not be normalised.
            max_angle: how far off the ray (radians, seen from ``origin``) a
                particle may be and still count as under the mouse.

        Returns:
            The particle's index, or None if none is within ``max_angle``.
        """
        d = np.asarray(direction, dtype=np.float64)
        d = d / np.linalg.norm(d)
        self._score_ray(self.simulation.system.x, ti.Vector(np.asarray(origin, np.float32)),
                        ti.Vector(d.astype(np.float32)))
        index = int(self._argmin())
        if index < 0 or self._best_score[None] > max_angle + 1e-3:
            return None
        return index

    def position(self, p: int) -> np.ndarray:
        """Position of particle ``p`` [m]."""
        return np.array(self.simulation.system.x[p], dtype=np.float64)

    # -- pins ---------------------------------------------------------------------

    @ti.kernel
    def _set_inverse_mass(self, p: ti.i32, inv_mass: ti.template(), v: ti.template(), w: float,
                          keep_velocity: ti.i32):
        # pins (w = 0, at rest), frees (w = 1 / m) or releases (keeping the hand's velocity) particle p
        inv_mass[p] = w
        if not keep_velocity:
            v[p] *= 0.0

    def is_pinned(self, p: int) -> bool:
        if p == self.grabbed:
            return self._restore_inv_mass == 0.0
        return float(self.simulation.system.inv_mass[p]) == 0.0

    def toggle_pin(self, p: int) -> bool:
        """Pin particle ``p`` where it is, or free it; returns whether it is now pinned.

        Toggling the grabbed particle decides whether it stays pinned when released.
        """
        system = self.simulation.system
        free_inv_mass = 1.0 / float(system.mass[p])
        if p == self.grabbed:
            self._restore_inv_mass = free_inv_mass if self._restore_inv_mass == 0.0 else 0.0
            return self._restore_inv_mass == 0.0
        pinned = not self.is_pinned(p)
        self._set_inverse_mass(p, system.inv_mass, system.v, 0.0 if pinned else free_inv_mass, 0)
        # Verlet and friends carry the particle's old motion in their history
        self.simulation.integrator.reset()
        return pinned

    # -- dragging -----------------------------------------------------------------

    def grab(self, p: int) -> None:
        """Start dragging particle ``p``; it is held until :meth:`release`."""
        if self.grabbed is not None:
            self.release()
        system = self.simulation.system
        self._restore_inv_mass = float(system.inv_mass[p])
        self._set_inverse_mass(p, system.inv_mass, system.v, 0.0, 0)
        self.grabbed = p
        self._held_from = self.position(p)
        self.target = self._held_from.copy()

    def drag_to(self, goal) -> None:
        """Move the target a ``follow`` fraction of the way to ``goal`` [m]."""
        if self.grabbed is not None:
            goal = np.asarray(goal, dtype=np.float64)
            self.target = self.target + self.follow * (goal - self.target)

    def release(self) -> None:
        """Let go: the particle is free again (unless pinned) with the hand's velocity."""
        if self.grabbed is None:
            return
        system = self.simulation.system
        self._set_inverse_mass(self.grabbed, system.inv_mass, system.v, self._restore_inv_mass,
                   self._restore_inv_mass > 0.0)
        self.grabbed, self.target, self._held_from = None, None, None

    def hold_paused(self) -> None:
        """While paused: put the grabbed particle on :attr:`target` at rest; nothing else moves.

        The next frame's drag then starts from where the particle is shown, so resuming
        moves it smoothly instead of in one jump from where it was grabbed.
        """
        if self.grabbed is None or np.array_equal(self.target, self._held_from):
            return
        self.simulation.system.set_particle(self.grabbed, self.target, np.zeros(3))
        self._held_from = self.target.copy()
        self.simulation.integrator.reset()  # Verlet's history must not remember the old place

    def step_frame(self, substeps: int) -> None:
        """Advance ``substeps`` steps, moving the grabbed particle towards :attr:`target`.

        Without a grab this is just ``simulation.step(substeps)``.
        """
        sim = self.simulation
        if self.grabbed is None:
            sim.step(substeps)
            return
        sim.step(substeps, drag=(self.grabbed, self._held_from, self.target))
        self._held_from = self.target.copy()

    # -- parameters ---------------------------------------------------------------

    def scale_springs(self, ks_scale: float | None = None, kd_scale: float | None = None) -> None:
        """Set every spring's stiffness and damping to its scene value times a factor."""
        self.ks_scale = self.ks_scale if ks_scale is None else float(ks_scale)
        self.kd_scale = self.kd_scale if kd_scale is None else float(kd_scale)
        self.simulation.system.scale_springs(self.ks_scale, self.kd_scale)

    def reset(self) -> None:
        """After the simulation was reset: drop the grab and apply the spring factors again."""
        self.grabbed, self.target, self._held_from = None, None, None
        if self.ks_scale != 1.0 or self.kd_scale != 1.0:
            self.scale_springs()
