"""Wind: moving air that drags every free particle towards its velocity.

The model is the scene's linear drag, but towards moving air instead of still
air, per unit mass so it does not depend on the cloth's resolution or mass::

    a_i = coupling * (u(x_i, t) - v_i)
    u(x, t) = speed * d * (1 + gust * g(phase)),  phase = 2 pi f (t - d.x / speed)

with ``d`` the unit direction. Gusts travel downwind at the air speed, so a
cape pinned along one edge ripples instead of swinging as one piece; ``g``
mixes two incommensurate sines so gusts do not repeat exactly. A pinned
particle feels nothing.
"""

import math

import numpy as np
import taichi as ti

from .scene import WindSpec
from .system import ForceTerm

__all__ = ["Wind"]


@ti.data_oriented
class Wind(ForceTerm):
    """A :class:`~sandbox.system.ForceTerm` for the scene's ``wind:`` key.

    Attributes:
        direction: unit vector the air moves to.
        speed: air speed [m/s]; the viewer's slider sets it.
        coupling: drag rate towards the air velocity [1/s].
        gust: relative gust amplitude (0 = steady).
        gust_frequency: [Hz].
        enabled: switched by the viewer; a disabled wind costs nothing.
    """

    def __init__(self, spec: WindSpec | None = None):
        spec = spec or WindSpec(enabled=False)
        d = np.asarray(spec.direction, dtype=np.float64)
        self.direction = tuple(float(c) for c in d / np.linalg.norm(d))
        self.speed = spec.speed
        self.coupling = spec.coupling
        self.gust = spec.gust
        self.gust_frequency = spec.gust_frequency
        self.enabled = spec.enabled

    @property
    def active(self) -> bool:
        return self.enabled and self.speed > 0.0

    @ti.kernel
    def _add(self, x: ti.template(), v: ti.template(), a: ti.template(), inv_mass: ti.template(),
             dx: float, dy: float, dz: float, speed: float, coupling: float, gust: float, omega: float,
             t: float, serial: ti.template()):
        # scalars, not a vector argument: a vector type would freeze its precision at import
        d = ti.Vector([dx, dy, dz])
        ti.loop_config(serialize=serial)
        for p in range(x.shape[0]):
            if inv_mass[p] > 0:
                # gusts are advected with the air: the phase is constant along x - u t
                phase = omega * (t - d.dot(x[p]) / speed)
                g = 0.6 * ti.sin(phase) + 0.4 * ti.sin(2.31 * phase + 1.0)
                u = speed * (1.0 + gust * g) * d
                a[p] += coupling * (u - v[p])   # a = coupling (u - v)

    def add_acceleration(self, system, x, v, a, t: float) -> None:
        if self.active:
            self._add(x, v, a, system.inv_mass, *self.direction, float(self.speed),
                      float(self.coupling), float(self.gust), 2.0 * math.pi * float(self.gust_frequency),
                      float(t), system.serial)
