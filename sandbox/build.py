"""Turn a frozen :class:`~sandbox.scene.Scene` into flat arrays (host side, numpy).

This is the one place where bodies become particles and springs; the Taichi
fields are filled from its output once, when a simulation is built.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .scene import ClothBody, ParticlesBody, PinGroup, Scene

__all__ = ["BodyLayout", "SystemArrays", "build_arrays", "cloth_pin_indices",
           "STRUCTURAL", "SHEAR", "BENDING", "EXPLICIT", "FAMILY_NAMES"]

STRUCTURAL, SHEAR, BENDING, EXPLICIT = 0, 1, 2, 3
FAMILY_NAMES = ("structural", "shear", "bending", "explicit")


@dataclass(frozen=True)
class BodyLayout:
    """Where one body lives in the global particle and spring arrays."""

    index: int
    type: str
    name: str
    first_particle: int
    n: int
    first_spring: int
    n_springs: int
    grid: tuple[int, int] | None = None          # (nx, ny) for a cloth
    triangles: np.ndarray | None = None           # (T, 3) global particle indices, cloth only

    @property
    def particles(self) -> range:
        return range(self.first_particle, self.first_particle + self.n)


@dataclass
class SystemArrays:
    positions: np.ndarray          # (N, 3)
    velocities: np.ndarray         # (N, 3)
    masses: np.ndarray             # (N,)
    pinned: np.ndarray             # (N,) bool
    springs: np.ndarray            # (S, 2) int
    rest_lengths: np.ndarray       # (S,)
    ks: np.ndarray                 # (S,)
    kd: np.ndarray                 # (S,)
    strain: np.ndarray             # (S,) bool: strain model ks (|d| - l0) / l0
    family: np.ndarray             # (S,) int: STRUCTURAL, SHEAR, BENDING or EXPLICIT
    bodies: list[BodyLayout] = field(default_factory=list)
    #: (global particle indices, motion spec) of every pin group or particle that moves
    moving_pins: list[tuple[np.ndarray, Any]] = field(default_factory=list)
    #: (S,) the strain (|d| - l0) / l0 past which each spring breaks; inf: never (None: no spring tears)
    tear_at: np.ndarray | None = None


def cloth_grid(body: ClothBody) -> np.ndarray:
    """Initial positions of a cloth, row-major from the top-left corner, shape (ny * nx, 3)."""
    nx, ny = body.resolution
    w, h = body.size
    u = np.linspace(-w / 2, w / 2, nx)
    s = np.linspace(h / 2, -h / 2, ny)            # row 0 is the top edge
    uu, ss = np.meshgrid(u, s)
    cx, cy, cz = body.position
    if body.orientation == "vertical":
        pts = np.stack([cx + uu, cy + ss, np.full_like(uu, cz)], axis=-1)
    else:  # horizontal: the top edge is at -z (far side), the cloth lies at y = cy
        pts = np.stack([cx + uu, np.full_like(uu, cy), cz - ss], axis=-1)
    return pts.reshape(-1, 3)


def cloth_pin_indices(body: ClothBody, pins=None) -> list[int]:
    """Local particle indices named by ``pins`` (corner/edge names or indices)."""
    nx, ny = body.resolution
    named = {
        "top_left": [0], "top_right": [nx - 1],
        "bottom_left": [nx * (ny - 1)], "bottom_right": [nx * ny - 1],
        "top_edge": list(range(nx)), "bottom_edge": list(range(nx * (ny - 1), nx * ny)),
        "left_edge": list(range(0, nx * ny, nx)), "right_edge": list(range(nx - 1, nx * ny, nx)),
    }
    out: list[int] = []
    for pin in body.pins if pins is None else pins:
        for item in pin.items if isinstance(pin, PinGroup) else [pin]:
            out.extend(named[item] if isinstance(item, str) else [item])
    return sorted(set(out))


def cloth_springs(nx: int, ny: int) -> tuple[np.ndarray, np.ndarray]:
    """Local spring pairs of an nx × ny grid and their family, structural first."""
    idx = np.arange(nx * ny).reshape(ny, nx)
    pairs, fams = [], []
    for fam, (a, b) in [
        (STRUCTURAL, (idx[:, :-1], idx[:, 1:])), (STRUCTURAL, (idx[:-1, :], idx[1:, :])),
        (SHEAR, (idx[:-1, :-1], idx[1:, 1:])), (SHEAR, (idx[:-1, 1:], idx[1:, :-1])),
        (BENDING, (idx[:, :-2], idx[:, 2:])), (BENDING, (idx[:-2, :], idx[2:, :])),
    ]:
        p = np.stack([a.ravel(), b.ravel()], axis=1)
        pairs.append(p)
        fams.append(np.full(len(p), fam))
    return np.concatenate(pairs), np.concatenate(fams)


def cloth_triangles(nx: int, ny: int) -> np.ndarray:
    """Two counter-clockwise (seen from +z for a vertical cloth) triangles per grid cell."""
    idx = np.arange(nx * ny).reshape(ny, nx)
    tl, tr, bl, br = idx[:-1, :-1], idx[:-1, 1:], idx[1:, :-1], idx[1:, 1:]
    t1 = np.stack([tl, bl, br], axis=-1).reshape(-1, 3)
    t2 = np.stack([tl, br, tr], axis=-1).reshape(-1, 3)
    return np.concatenate([t1, t2])


def build_arrays(scene: Scene) -> SystemArrays:
    """Flatten the bodies of ``scene`` into global particle and spring arrays."""
    pos, vel, mass, pinned = [], [], [], []
    springs, rest, ks, kd, strain, family, tear = [], [], [], [], [], [], []
    never = lambda value: np.inf if value is None else value
    bodies: list[BodyLayout] = []
    moving: list[tuple[np.ndarray, Any]] = []
    n_particles = n_springs = 0
    for b, body in enumerate(scene.bodies):
        if isinstance(body, ParticlesBody):
            p = np.array([q.position for q in body.particles], dtype=np.float64)
            pos.append(p)
            vel.append(np.array([q.velocity for q in body.particles], dtype=np.float64))
            mass.append(np.array([q.mass for q in body.particles], dtype=np.float64))
            pinned.append(np.array([q.pinned for q in body.particles], dtype=bool))
            pairs = np.array([(s.i, s.j) for s in body.springs], dtype=np.int64).reshape(-1, 2)
            springs.append(pairs + n_particles)
            lengths = np.linalg.norm(p[pairs[:, 1]] - p[pairs[:, 0]], axis=1) if len(pairs) else np.zeros(0)
            rest.append(np.array([s.rest_length if s.rest_length is not None else lengths[k]
                                  for k, s in enumerate(body.springs)], dtype=np.float64))
            ks.append(np.array([s.ks for s in body.springs], dtype=np.float64))
            kd.append(np.array([s.kd for s in body.springs], dtype=np.float64))
            strain.append(np.array([s.model == "strain" for s in body.springs], dtype=bool))
            tear.append(np.array([never(s.tear_at) for s in body.springs], dtype=np.float64))
            family.append(np.full(len(pairs), EXPLICIT))
            layout = BodyLayout(b, "particles", body.name or f"body{b}", n_particles, len(p),
                                n_springs, len(pairs))
            moving += [(np.array([n_particles + k]), q.motion) for k, q in enumerate(body.particles)
                       if q.motion is not None]
        else:
            nx, ny = body.resolution
            p = cloth_grid(body)
            pos.append(p)
            vel.append(np.zeros_like(p))
            mass.append(np.full(len(p), body.mass / len(p)))
            pin = np.zeros(len(p), dtype=bool)
            pin[cloth_pin_indices(body)] = True
            pinned.append(pin)
            pairs, fams = cloth_springs(nx, ny)
            springs.append(pairs + n_particles)
            rest.append(np.linalg.norm(p[pairs[:, 1]] - p[pairs[:, 0]], axis=1))
            params = [body.springs.structural, body.springs.shear, body.springs.bending]
            ks.append(np.array([params[f].ks for f in fams], dtype=np.float64))
            kd.append(np.array([params[f].kd for f in fams], dtype=np.float64))
            strain.append(np.array([params[f].model == "strain" for f in fams], dtype=bool))
            tear.append(np.array([never(params[f].tear_at) for f in fams], dtype=np.float64))
            family.append(fams)
            layout = BodyLayout(b, "cloth", body.name or f"cloth{b}", n_particles, len(p), n_springs,
                                len(pairs), (nx, ny), cloth_triangles(nx, ny) + n_particles)
            moving += [(np.asarray(cloth_pin_indices(body, [pin]), dtype=np.int64) + n_particles, pin.motion)
                       for pin in body.pins if isinstance(pin, PinGroup) and pin.motion is not None]
        bodies.append(layout)
        n_particles += layout.n
        n_springs += layout.n_springs
    cat = np.concatenate
    return SystemArrays(cat(pos), cat(vel), cat(mass), cat(pinned), cat(springs).reshape(-1, 2).astype(np.int32),
                        cat(rest), cat(ks), cat(kd), cat(strain), cat(family).astype(np.int32), bodies, moving,
                        tear_at=cat(tear).reshape(-1))
