"""The trail: the recent path of chosen particles, drawn as fading line segments.

A scene's ``trail: {particles: [1], frames: 240}`` (or ``--trail 1``) keeps the positions of
those particles at each of the last ``frames`` shown frames, so explicit Euler's outward
spiral on ``euler_spiral.yaml`` is seen as a spiral. A frame adds a point only when the
simulated time moved (a paused viewer keeps its trail); time going back (a reset) clears it.
"""

from __future__ import annotations

import numpy as np
import taichi as ti

__all__ = ["Trail", "trail_of"]

NEW, OLD = np.array([1.0, 0.62, 0.15]), np.array([0.16, 0.18, 0.22])  # fades into the background


def trail_of(simulation) -> "Trail | None":
    """The simulation's trail, or None when its scene asks for none."""
    spec = getattr(simulation.scene, "trail", None)
    return Trail(simulation, spec.particles, spec.frames) if spec is not None else None


class Trail:
    """Ring buffers of the chosen particles' positions and the line segments that draw them.

    Args:
        particles: global particle indices (checked against the scene when it is loaded).
        frames: points kept per particle (the newest is the particle's position now).
    """

    def __init__(self, simulation, particles, frames: int = 240):
        self.simulation, self.particles, self.frames = simulation, np.asarray(particles, int), int(frames)
        self.points = np.zeros((len(self.particles), self.frames, 3), np.float32)
        self.count, self.head, self.time = 0, 0, None
        segments = len(self.particles) * (self.frames - 1)
        self.vertices = ti.Vector.field(3, ti.f32, 2 * segments)
        self.colours = ti.Vector.field(3, ti.f32, 2 * segments)
        self.drawn = 0

    def update(self) -> None:
        """Add the current positions if time moved; rebuild the segments (oldest first)."""
        t = self.simulation.time
        if self.time is not None and t < self.time:  # reset
            self.count = self.head = 0
        if self.time is None or t != self.time or self.count == 0:
            positions = self.simulation.system.x.to_numpy()[self.particles]
            self.points[:, self.head] = positions
            self.head = (self.head + 1) % self.frames
            self.count = min(self.count + 1, self.frames)
            self._build()
        self.time = t

    def _build(self) -> None:
        order = (self.head - self.count + np.arange(self.count)) % self.frames  # oldest .. newest
        path = self.points[:, order]                                           # (P, count, 3)
        if self.count < 2:
            self.drawn = 0
            return
        ends = np.stack([path[:, :-1], path[:, 1:]], axis=2).reshape(-1, 3)    # segment pairs
        age = np.linspace(0.0, 1.0, self.count)
        shade = np.outer(age, NEW) + np.outer(1 - age, OLD)                    # newest brightest
        colours = np.broadcast_to(np.stack([shade[:-1], shade[1:]], axis=1), (len(self.particles),
                                                                            self.count - 1, 2, 3)).reshape(-1, 3)
        self.drawn = len(ends)
        full_v = np.zeros((self.vertices.shape[0], 3), np.float32)
        full_c = np.zeros_like(full_v)
        full_v[:self.drawn], full_c[:self.drawn] = ends, colours
        self.vertices.from_numpy(full_v)
        self.colours.from_numpy(full_c)

    def draw(self, scene, width: float = 2.0) -> None:
        if self.drawn:
            scene.lines(self.vertices, width=width, per_vertex_color=self.colours, vertex_count=self.drawn)
