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

from . import runtime
from .scene import WindSpec
from .forces import ForceTerm
from .kernels import dot3, zeros

__all__ = ["Wind"]

_PARAMS = ("speed", "coupling", "gust", "gust_frequency", "enabled")


@ti.data_oriented
class Wind(ForceTerm):
    """A fused :class:`~sandbox.forces.ForceTerm` for the scene's ``wind:`` key.

    The parameters are runtime values (fields): the viewer changes them
    between frames without recompiling the step.

    Attributes:
        direction: unit vector the air moves to.
        speed: air speed [m/s]; the viewer's slider sets it.
        coupling: drag rate towards the air velocity [1/s].
        gust: relative gust amplitude (0 = steady).
        gust_frequency: [Hz].
        enabled: switched by the viewer; a disabled wind adds nothing.
    """

    def __init__(self, spec: WindSpec | None = None):
        spec = spec or WindSpec(enabled=False)
        d = np.asarray(spec.direction, dtype=np.float64)
        self._values = {}
        # (d_x, d_y, d_z, speed, coupling, gust, omega = 2 pi f, on) as one small field
        fp = runtime.float_type()
        self._field = ti.field(fp, 8)
        self._np_type = np.float32 if fp == ti.f32 else np.float64
        self.direction = tuple(float(c) for c in d / np.linalg.norm(d))
        for key in _PARAMS:
            setattr(self, key, getattr(spec, key))

    def __setattr__(self, key, value):
        object.__setattr__(self, key, value)
        if key in _PARAMS or key == "direction":
            self._values[key] = value
            if len(self._values) == len(_PARAMS) + 1:
                self._sync()

    def _sync(self) -> None:
        v = self._values
        packed = [*v["direction"], float(v["speed"]), float(v["coupling"]), float(v["gust"]),
                  2.0 * math.pi * float(v["gust_frequency"]), 1.0 if self.active else 0.0]
        if packed != getattr(self, "_packed", None):
            object.__setattr__(self, "_packed", packed)
            values = np.asarray(packed, dtype=self._np_type)
            runtime.upload(self._field, values)

    @property
    def active(self) -> bool:
        return bool(self._values.get("enabled")) and float(self._values.get("speed", 0.0)) > 0.0

    @ti.func
    def acceleration(self, x, v, p, t):
        w = ti.static(self._field)
        acc = zeros(w.dtype, 3)
        if w[7] > 0:
            d = ti.Vector([w[0], w[1], w[2]])
            speed = w[3]
            # gusts are advected with the air: the phase is constant along x - u t
            phase = w[6] * (t - dot3(d, x[p]) / speed)
            g = 0.6 * ti.sin(phase) + 0.4 * ti.sin(2.31 * phase + 1.0)
            u = speed * (1.0 + w[5] * g) * d
            acc = w[4] * (u - v[p])   # a = coupling (u - v)
        return acc

    @ti.func
    def differential(self, x, v, dx, dv, p, t):
        # the change of the acceleration above for dx, dv (for implicit integrators): the gust's
        # phase moves with x, the coupling pulls against v
        w = ti.static(self._field)
        da = zeros(w.dtype, 3)
        if w[7] > 0:
            d = ti.Vector([w[0], w[1], w[2]])
            phase = w[6] * (t - dot3(d, x[p]) / w[3])
            slope = 0.6 * ti.cos(phase) + 0.924 * ti.cos(2.31 * phase + 1.0)  # dg / dphase
            da = -w[4] * (w[5] * w[6] * slope * dot3(d, dx[p]) * d + dv[p])
        return da
