"""An orbit camera: a target, a distance and two angles; rays for picking, projection for tests."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["OrbitCamera"]

WORLD_UP = np.array([0.0, 1.0, 0.0])
MAX_PITCH = math.radians(89.0)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


@dataclass
class OrbitCamera:
    """Looks at ``target`` from ``distance`` [m]; ``yaw`` turns about +y, ``pitch`` raises the eye.

    ``yaw = pitch = 0`` puts the eye on the +z side looking towards -z, the
    front of a vertical cloth. ``fov`` is the vertical field of view [deg].
    ``shift`` slides the picture sideways so the target appears at that
    horizontal position in [-1, 1] (0: the middle; the window's panel covers
    the right, so it shows the target at ``-PANEL_WIDTH``, the middle of the rest).
    """

    target: np.ndarray
    distance: float
    yaw: float = 0.0
    pitch: float = 0.0
    fov: float = 45.0
    shift: float = 0.0
    #: the pose the camera moves with (see :meth:`track`), None until the first call
    tracked: tuple | None = None

    @classmethod
    def framing(cls, lo, hi, spec=None) -> OrbitCamera:
        """A camera that shows the box ``lo``–``hi`` [m], or the scene's ``camera:`` spec."""
        lo, hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
        fov = spec.fov if spec is not None else 45.0
        centre = (lo + hi) / 2
        target = np.asarray(spec.target, dtype=np.float64) if spec is not None and spec.target else centre
        if spec is not None and spec.position is not None:
            offset = np.asarray(spec.position, dtype=np.float64) - target
            distance = float(np.linalg.norm(offset)) or 1.0
            return cls(target, distance, math.atan2(offset[0], offset[2]),
                       math.asin(max(-1.0, min(1.0, offset[1] / distance))), fov)
        radius = max(float(np.linalg.norm(hi - lo)) / 2, 0.05)
        # the bounding sphere fits the vertical field of view, with a margin
        distance = 1.15 * radius / math.sin(math.radians(fov) / 2)
        return cls(target, distance, math.radians(25.0), math.radians(12.0), fov)

    # -- pose -----------------------------------------------------------------------

    def _orbit_eye(self) -> np.ndarray:
        cp = math.cos(self.pitch)
        return self.target + self.distance * np.array(
            [cp * math.sin(self.yaw), math.sin(self.pitch), cp * math.cos(self.yaw)])

    def _slide(self, aspect: float) -> np.ndarray:
        # eye and look-at point move together along `right`: the target lands at x = shift
        _, right, _ = self.basis()
        return -self.shift * self.distance * math.tan(math.radians(self.fov) / 2) * aspect * right

    def eye(self, aspect: float = 16 / 9) -> np.ndarray:
        """The eye [m] (with ``shift``, it depends on the view's width / height ``aspect``)."""
        eye = self._orbit_eye()
        return eye + self._slide(aspect) if self.shift else eye

    def basis(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Unit ``forward``, ``right`` and ``up`` vectors of the view."""
        forward = _unit(self.target - self._orbit_eye())
        right = _unit(np.cross(forward, WORLD_UP))
        return forward, right, np.cross(right, forward)

    def metres_per_pixel(self, height_px: int) -> float:
        """Size of a pixel at the target's depth [m]: draws a radius in pixels."""
        return 2 * self.distance * math.tan(math.radians(self.fov) / 2) / max(height_px, 1)

    def track(self, point, rotation=None) -> None:
        """Move with ``point`` [m] (a following camera): the target keeps its offset from it.

        With a ``rotation`` (3x3, world from body) the camera rides along: the target turns with
        the body about ``point``, and the view turns with the body's heading about +y.
        """
        point = np.asarray(point, dtype=np.float64)
        rotation = np.eye(3) if rotation is None else np.asarray(rotation, dtype=np.float64)
        if self.tracked is not None:
            last_point, last_rotation = self.tracked
            turn = rotation @ last_rotation.T
            self.target = point + turn @ (self.target - last_point)
            self.yaw += math.atan2(turn[0, 2], turn[0, 0])  # the turn's angle about +y
        self.tracked = (point, rotation)

    def orbit(self, dyaw: float, dpitch: float) -> None:
        """Turn about the target [rad]."""
        self.yaw += dyaw
        self.pitch = max(-MAX_PITCH, min(MAX_PITCH, self.pitch + dpitch))

    def pan(self, dx: float, dy: float) -> None:
        """Slide the view by fractions of its height; the scene follows the mouse."""
        _, right, up = self.basis()
        height = 2 * self.distance * math.tan(math.radians(self.fov) / 2)
        self.target = self.target - height * (dx * right + dy * up)

    def zoom(self, factor: float) -> None:
        """Move the eye towards (factor < 1) or away from the target."""
        self.distance = max(1e-3, self.distance * factor)

    # -- screen ---------------------------------------------------------------------

    def ray(self, u: float, v: float, aspect: float) -> tuple[np.ndarray, np.ndarray]:
        """Eye and unit direction through the window point ``(u, v)`` in [0, 1]², v up."""
        forward, right, up = self.basis()
        h = math.tan(math.radians(self.fov) / 2)
        d = forward + (2 * u - 1) * h * aspect * right + (2 * v - 1) * h * up
        return self.eye(aspect), _unit(d)

    def project(self, point, width: int, height: int) -> tuple[float, float]:
        """Pixel ``(column, row)`` of a world point, row 0 at the top (as X and xdotool count)."""
        forward, right, up = self.basis()
        rel = np.asarray(point, dtype=np.float64) - self.eye(width / height)
        depth = rel @ forward
        h = math.tan(math.radians(self.fov) / 2)
        x = (rel @ right) / (depth * h * width / height)
        y = (rel @ up) / (depth * h)
        return (x + 1) / 2 * width, (1 - y) / 2 * height

    def plane_point(self, u: float, v: float, aspect: float, through) -> np.ndarray:
        """Where the ray through ``(u, v)`` meets the plane facing the camera through ``through``."""
        eye, d = self.ray(u, v, aspect)
        forward = self.basis()[0]
        s = (np.asarray(through, dtype=np.float64) - eye) @ forward / (d @ forward)
        return eye + s * d

    def apply(self, camera, aspect: float = 16 / 9) -> None:
        """Pose a ``ti.ui.Camera`` for a view of width / height ``aspect``."""
        slide = self._slide(aspect) if self.shift else 0.0
        camera.position(*(self._orbit_eye() + slide))
        camera.lookat(*(self.target + slide))
        camera.up(*WORLD_UP)
        camera.fov(self.fov)
