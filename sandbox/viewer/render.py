"""Drawing a simulation into a GGUI scene; shared by the window and the video backend.

Everything drawn is read from the simulation's Taichi fields by kernels (a
float32 copy of the positions, normals from the cloth grid, the pinned
particles gathered into a short list), so a frame copies nothing to numpy.
"""

from dataclasses import dataclass

import numpy as np
import taichi as ti

from ..build import STRUCTURAL

__all__ = ["DrawOptions", "SceneRenderer", "scene_bounds"]

BACKGROUND = (0.11, 0.12, 0.15)
CLOTH_COLOURS = [((0.78, 0.16, 0.16), (0.93, 0.88, 0.80)),   # cape red and cream
                 ((0.18, 0.42, 0.75), (0.88, 0.90, 0.93)),
                 ((0.20, 0.60, 0.35), (0.90, 0.92, 0.85))]
PARTICLE_COLOUR = (0.95, 0.80, 0.30)
PIN_COLOUR = (0.95, 0.25, 0.85)
SPRING_COLOUR = (0.70, 0.72, 0.78)
MARKER_COLOUR = (1.0, 1.0, 0.2)
OBSTACLE_COLOUR = (0.55, 0.58, 0.62)
GROUND_COLOUR = (0.32, 0.34, 0.33)


@dataclass
class DrawOptions:
    """What to draw; the window's panel toggles these."""

    mesh: bool = True
    checker: bool = True
    wireframe: bool = False
    particles: bool = False
    springs: bool = False
    pins: bool = True


def scene_bounds(simulation) -> tuple[np.ndarray, np.ndarray]:
    """Axis-aligned bounds of the scene's initial particles [m], stretched downwards for what falls."""
    positions = simulation.system.arrays.positions
    lo, hi = positions.min(axis=0), positions.max(axis=0)
    g = np.asarray(simulation.scene.gravity, dtype=np.float64)
    if np.linalg.norm(g) > 0:
        drop = 0.35 * float(np.linalg.norm(hi - lo)) * g / np.linalg.norm(g)
        lo, hi = np.minimum(lo, lo + drop), np.maximum(hi, hi + drop)
    return lo, hi


@ti.data_oriented
class SceneRenderer:
    """Fields and kernels that turn a simulation's state into GGUI draw calls.

    Args:
        simulation: the :class:`~sandbox.Simulation` to draw.
    """

    def __init__(self, simulation):
        self.simulation = simulation
        system = simulation.system
        n = system.n
        self.pos = ti.Vector.field(3, ti.f32, n)
        self.normal = ti.Vector.field(3, ti.f32, n)
        self.colour = ti.Vector.field(3, ti.f32, n)
        self.pinned = ti.Vector.field(3, ti.f32, n)
        self.marker = ti.Vector.field(3, ti.f32, 1)
        self.cloths = [b for b in system.bodies if b.type == "cloth"]
        self.loose = [b for b in system.bodies if b.type != "cloth"]
        triangles = [b.triangles for b in self.cloths]
        self.n_triangles = sum(len(t) for t in triangles)
        # the mesh has its own three corners per triangle, so a checker square ends
        # sharply at a grid line instead of blending across the neighbouring cells
        corners = max(3 * self.n_triangles, 3)
        self.triangles = ti.field(ti.i32, corners)
        self.mesh_pos = ti.Vector.field(3, ti.f32, corners)
        self.mesh_normal = ti.Vector.field(3, ti.f32, corners)
        self.mesh_checker = ti.Vector.field(3, ti.f32, corners)
        self.mesh_plain = ti.Vector.field(3, ti.f32, corners)
        if self.n_triangles:
            self.triangles.from_numpy(np.concatenate(triangles).reshape(-1).astype(np.int32))
        self.n_springs = system.n_springs
        self.springs = ti.field(ti.i32, max(2 * self.n_springs, 2))
        if self.n_springs:
            self.springs.from_numpy(system.arrays.springs.reshape(-1).astype(np.int32))
        self._upload_colours()
        structural = system.arrays.rest_lengths[system.arrays.family == STRUCTURAL]
        spacing = float(np.median(structural)) if len(structural) else 0.0
        lo, hi = scene_bounds(simulation)
        size = float(np.linalg.norm(hi - lo)) or 1.0
        self.radius = spacing * 0.22 if spacing > 0 else size * 0.01
        self.n_pinned = 0
        self._build_obstacles(size)

    def _upload_colours(self):
        n = self.simulation.system.n
        self.colour.from_numpy(np.tile(np.float32(PARTICLE_COLOUR), (n, 1)))
        checker, plain = [], []
        for k, body in enumerate(self.cloths):
            nx, ny = body.grid
            dark, light = CLOTH_COLOURS[k % len(CLOTH_COLOURS)]
            square = max(1, round(max(nx - 1, ny - 1) / 8))  # about eight squares across
            # build.cloth_triangles: all first triangles of the cells row by row, then all second ones
            i, j = np.meshgrid(np.arange(nx - 1), np.arange(ny - 1))
            odd = np.tile((((i // square) + (j // square)) % 2).reshape(-1).astype(bool), 2)
            face = np.where(odd[:, None], light, dark)
            checker.append(np.repeat(face, 3, axis=0))
            plain.append(np.tile(np.float32(dark), (3 * len(odd), 1)))
        if checker:
            self.mesh_checker.from_numpy(np.concatenate(checker).astype(np.float32))
            self.mesh_plain.from_numpy(np.concatenate(plain).astype(np.float32))

    def _build_obstacles(self, extent: float):
        from .shapes import obstacle_mesh

        self.obstacles = []  # (obstacle, body points, body normals, world points, world normals, indices)
        for obstacle in getattr(self.simulation, "obstacles", None) or []:
            points, normals, tris = obstacle_mesh(obstacle, extent)
            fields = [ti.Vector.field(3, ti.f32, len(points)) for _ in range(4)]
            fields[0].from_numpy(points.astype(np.float32))
            fields[1].from_numpy(normals.astype(np.float32))
            indices = ti.field(ti.i32, tris.size)
            indices.from_numpy(tris.reshape(-1).astype(np.int32))
            self.obstacles.append((obstacle, *fields, indices))
            self._pose(obstacle, *fields, 0.0)

    def _pose(self, obstacle, body, body_n, world, world_n, t: float):
        pose = obstacle.state_at(t)
        self._transform(body, body_n, world, world_n, ti.Matrix(pose.rotation.astype(np.float32)),
                        ti.Vector(pose.center.astype(np.float32)))

    @ti.kernel
    def _transform(self, body: ti.template(), body_n: ti.template(), world: ti.template(),
                   world_n: ti.template(), rotation: ti.types.matrix(3, 3, ti.f32),
                   centre: ti.types.vector(3, ti.f32)):
        # x_world = centre + R q_body
        for k in body:
            world[k] = centre + rotation @ body[k]
            world_n[k] = rotation @ body_n[k]

    # -- per-frame kernels --------------------------------------------------------------

    @ti.kernel
    def _copy_positions(self, x: ti.template()):
        for p in x:
            self.pos[p] = ti.cast(x[p], ti.f32)

    @ti.kernel
    def _grid_normals(self, first: ti.i32, nx: ti.i32, ny: ti.i32):
        # central differences on the grid: n = (x_right - x_left) x (x_up - x_down)
        for k in range(nx * ny):
            i, j = k % nx, k // nx
            left = first + j * nx + ti.max(i - 1, 0)
            right = first + j * nx + ti.min(i + 1, nx - 1)
            up = first + ti.max(j - 1, 0) * nx + i
            down = first + ti.min(j + 1, ny - 1) * nx + i
            n = (self.pos[right] - self.pos[left]).cross(self.pos[up] - self.pos[down])
            length = n.norm()
            self.normal[first + k] = n / length if length > 1e-12 else ti.Vector([0.0, 0.0, 1.0])

    @ti.kernel
    def _mesh_corners(self):
        for k in self.triangles:
            self.mesh_pos[k] = self.pos[self.triangles[k]]
            self.mesh_normal[k] = self.normal[self.triangles[k]]

    @ti.kernel
    def _gather_pinned(self, inv_mass: ti.template()) -> ti.i32:
        count = 0
        for p in inv_mass:
            if inv_mass[p] == 0:
                self.pinned[ti.atomic_add(count, 1)] = self.pos[p]
        return count

    def update(self) -> None:
        """Read the simulation's current state into the draw fields."""
        system = self.simulation.system
        self._copy_positions(system.x)
        for body in self.cloths:
            self._grid_normals(body.first_particle, *body.grid)
        if self.n_triangles:
            self._mesh_corners()
        self.n_pinned = int(self._gather_pinned(system.inv_mass))
        for obstacle, *fields in self.obstacles:
            if obstacle.moving:
                self._pose(obstacle, *fields[:4], system.time)

    # -- drawing ------------------------------------------------------------------------

    def draw(self, scene, options: DrawOptions, eye, marker=None) -> None:
        """Add the simulation to a ``ti.ui.Scene`` (call :meth:`update` first).

        Args:
            scene: the GGUI scene, camera already set.
            options: what to draw.
            eye: camera position [m], where the head light sits.
            marker: a point to highlight [m] (the particle under the mouse), or None.
        """
        scene.ambient_light((0.35, 0.35, 0.38))
        scene.point_light(pos=tuple(float(c) for c in eye), color=(0.85, 0.85, 0.85))
        scene.point_light(pos=(float(eye[0]) + 5.0, float(eye[1]) + 10.0, float(eye[2]) - 3.0),
                          color=(0.35, 0.35, 0.35))
        for obstacle, _, _, world, world_n, indices in self.obstacles:
            colour = GROUND_COLOUR if obstacle.type == "plane" else OBSTACLE_COLOUR
            scene.mesh(world, indices=indices, normals=world_n, color=colour, two_sided=True)
        if self.n_triangles and (options.mesh or options.wireframe):
            if options.mesh:
                scene.mesh(self.mesh_pos, normals=self.mesh_normal,
                           per_vertex_color=self.mesh_checker if options.checker else self.mesh_plain,
                           two_sided=True)
            if options.wireframe:
                scene.mesh(self.pos, indices=self.triangles, color=(0.08, 0.08, 0.08), show_wireframe=True)
        if self.n_springs:
            if options.springs:
                scene.lines(self.pos, width=1.0, indices=self.springs, color=SPRING_COLOUR)
            else:
                for body in self.loose:  # free-form bodies always show their springs
                    if body.spring_count:
                        scene.lines(self.pos, width=1.0, indices=self.springs, color=SPRING_COLOUR,
                                    index_offset=2 * body.first_spring, index_count=2 * body.spring_count)
        if options.particles:
            scene.particles(self.pos, radius=self.radius, per_vertex_color=self.colour)
        else:
            for body in self.loose:
                scene.particles(self.pos, radius=self.radius, per_vertex_color=self.colour,
                                index_offset=body.first_particle, index_count=body.particle_count)
        if options.pins and self.n_pinned:
            scene.particles(self.pinned, radius=self.radius * 1.6, color=PIN_COLOUR, index_count=self.n_pinned)
        if marker is not None:
            self.marker[0] = ti.Vector([float(c) for c in marker])
            scene.particles(self.marker, radius=self.radius * 2.0, color=MARKER_COLOUR)
