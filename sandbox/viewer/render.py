"""Drawing a simulation into a GGUI scene; shared by the window and the video backend.

Everything drawn is read from the simulation's Taichi fields by one kernel a
frame (a float32 copy of the positions, normals from the cloth grid, the
corners of the cloth and obstacle triangles, the pinned particles gathered
into a short list), so a frame copies nothing to numpy. The ground's grid is
thin quads facing the camera in the same triangle soup (another kernel, when the
view changes), not GGUI lines: a lines draw costs lavapipe a compute pass besides
the lines, 1.9 ms of a 12 ms frame of the cape at 1280x720 on the 2-core VM, the quads
1.3 (a thin triangle costs a software rasteriser by its length, whoever draws it).
"""

import time
from collections import deque
from dataclasses import dataclass

import numpy as np
import taichi as ti

from ..build import STRUCTURAL
from ..kernels import Launch
from .shapes import obstacle_mesh
from .trail import trail_of

__all__ = ["DrawOptions", "SceneRenderer", "StageClock", "scene_bounds", "image_into"]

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
GRID_COLOUR = (0.45, 0.47, 0.46)
#: the lights, relative to the camera (right, up, back) in camera distances, and their colours: a
#: strong key light above and to the left, a dim fill from the right that keeps the shadow sides
#: readable, and a little ambient light; together they keep a white square under 1 and folds visible
KEY_LIGHT = ((-1.2, 2.0, 0.6), (0.80, 0.78, 0.74))
FILL_LIGHT = ((1.5, 0.3, 0.2), (0.28, 0.30, 0.34))
AMBIENT = (0.22, 0.22, 0.24)
#: drawn radii [px of a 720 px high frame, scaled with the frame] (constant on screen, so a lone
#: particle is visible at any distance, and a thumbnail looks like the full-size video)
PARTICLE_PX, LOOSE_PARTICLE_PX, PIN_PX, MARKER_PX = 2.5, 8.0, 4.0, 7.0
#: the ground grid's line width [px of the view, whatever its size: a line stays a line]
GRID_PX = 1.0
REFERENCE_HEIGHT_PX = 720


@dataclass
class DrawOptions:
    """What to draw; the window's panel toggles these."""

    mesh: bool = True
    checker: bool = True
    wireframe: bool = False
    particles: bool = False
    springs: bool = False
    pins: bool = True


class StageClock:
    """Wall-clock time of each stage of the last frames, for benchmarks: ``start()``, then ``lap(stage)``.

    A lap costs about a microsecond; each stage keeps its last ``keep`` times [s].
    """

    def __init__(self, keep: int = 600):
        self.keep = keep
        self.times: dict[str, deque] = {}
        self._last = time.perf_counter()

    def start(self) -> None:
        self._last = time.perf_counter()

    def lap(self, stage: str) -> None:
        """Book the time since the last ``start`` or ``lap`` to ``stage``."""
        now = time.perf_counter()
        self.times.setdefault(stage, deque(maxlen=self.keep)).append(now - self._last)
        self._last = now

    def medians(self) -> dict[str, float]:
        """The median time of each stage [s], in the order the stages first ran."""
        return {stage: float(np.median(times)) for stage, times in self.times.items() if times}

    def means(self) -> dict[str, float]:
        """The mean time of each stage [s]; unlike the medians, these add up to the mean frame."""
        return {stage: float(np.mean(times)) for stage, times in self.times.items() if times}

    def clear(self) -> None:
        self.times.clear()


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
    """Fields and a kernel that turn a simulation's state into GGUI draw calls.

    Everything solid is one triangle soup with its own three corners per
    triangle: the obstacles first (body-frame corners, posed each frame), then
    the cloths (so a checker square ends sharply at a grid line instead of
    blending across the neighbouring cells). GGUI copies a field into a vertex
    buffer with one kernel per draw call, so one soup is one copy and one draw.

    Args:
        simulation: the :class:`~sandbox.Simulation` to draw.
    """

    def __init__(self, simulation):
        self.simulation = simulation
        system = simulation.system
        n = self.n = system.n
        #: compile-time flag of the kernel's loops: serial for small systems on the CPU
        self.serial = bool(getattr(system, "serial", False))
        self.pos = ti.Vector.field(3, ti.f32, n)
        self.normal = ti.Vector.field(3, ti.f32, n)
        self.colour = ti.Vector.field(3, ti.f32, n)
        self.pinned = ti.Vector.field(3, ti.f32, n)
        self.marker = ti.Vector.field(3, ti.f32, 1)
        #: the mean particle position [m] at the last update (what a following camera tracks)
        self.centre_field = ti.Vector.field(3, ti.f32, ())
        self.cloths = [b for b in system.bodies if b.type == "cloth"]
        self.loose = [b for b in system.bodies if b.type != "cloth"]
        #: (first particle, nx, ny) of every cloth: the normals' stencil, unrolled at compile time
        self.grids = tuple((int(b.first_particle), int(b.grid[0]), int(b.grid[1])) for b in self.cloths)
        triangles = [b.triangles for b in self.cloths]
        self.n_triangles = sum(len(t) for t in triangles)
        #: the cloths' triangles as particle indices (host copy: GGUI takes numpy indices without a copy)
        self.triangle_indices = (np.concatenate(triangles).reshape(-1).astype(np.int32) if self.n_triangles
                                 else np.zeros(3, np.int32))
        self.triangles = ti.field(ti.i32, len(self.triangle_indices))
        self._uploads = []   # (field, values) for the one upload at the end (see _upload)
        self._queue(self.triangles, self.triangle_indices)
        # tearing: the spring along each triangle edge (corner k to the next); a triangle with a
        # broken edge is collapsed to a point, so the mesh splits where the cloth tore
        self.tearing = bool(getattr(system, "tearing", False)) and self.n_triangles > 0
        self.edge_springs = ti.field(ti.i32, len(self.triangle_indices) if self.tearing else 1)
        if self.tearing:
            corners = self.triangle_indices.reshape(-1, 3)
            edges = np.stack([corners, np.roll(corners, -1, axis=1)], axis=-1).reshape(-1, 2)
            self._queue(self.edge_springs, system.spring_index(edges))
        self.n_springs = system.n_springs
        self.spring_indices = (system.arrays.springs.reshape(-1).astype(np.int32) if self.n_springs
                               else np.zeros(2, np.int32))
        structural = system.arrays.rest_lengths[system.arrays.family == STRUCTURAL]
        spacing = float(np.median(structural)) if len(structural) else 0.0
        lo, hi = scene_bounds(simulation)
        size = float(np.linalg.norm(hi - lo)) or 1.0
        self.spacing = spacing
        self.radius = spacing * 0.22 if spacing > 0 else size * 0.01
        self.n_pinned = 0
        self._build_mesh(size)
        self._upload_all()
        self._pinned_count = np.zeros(1, np.int32)
        self._launch_update = Launch(self, "_update")
        self._launch_grid = Launch(self, "_place_grid")
        #: the scene's trail: key, the recent path of chosen particles (sandbox/viewer/trail.py)
        self.trail = trail_of(simulation)

    def _build_mesh(self, extent: float):
        points, normals, colours, owner = [], [], [], []
        self.obstacles = getattr(self.simulation, "obstacles", None) or []
        for k, obstacle in enumerate(self.obstacles):
            p, nrm, tris = obstacle_mesh(obstacle, extent)
            corners = tris.reshape(-1)
            points.append(p[corners])
            normals.append(nrm[corners])
            colour = GROUND_COLOUR if obstacle.type == "plane" else OBSTACLE_COLOUR
            colours.append(np.tile(np.float32(colour), (len(corners), 1)))
            owner.append(np.full(len(corners), k, np.int32))
        self._build_grid(extent)
        #: corners in the soup: the grid's quads first, then the obstacles', then the cloths'
        self.n_obstacle_corners = sum(len(o) for o in owner)
        self.first_cloth_corner = self.n_grid_corners + self.n_obstacle_corners
        self.n_corners = self.first_cloth_corner + 3 * self.n_triangles
        m, c = max(self.n_obstacle_corners, 1), max(self.n_corners, 1)
        self.obstacle_body = ti.Vector.field(3, ti.f32, m)
        self.obstacle_body_normal = ti.Vector.field(3, ti.f32, m)
        self.obstacle_of = ti.field(ti.i32, m)
        self.mesh_pos = ti.Vector.field(3, ti.f32, c)
        self.mesh_normal = ti.Vector.field(3, ti.f32, c)
        self.mesh_checker = ti.Vector.field(3, ti.f32, c)
        self.mesh_plain = ti.Vector.field(3, ti.f32, c)
        if self.n_obstacle_corners:
            self._queue(self.obstacle_body, np.concatenate(points))
            self._queue(self.obstacle_body_normal, np.concatenate(normals))
            self._queue(self.obstacle_of, np.concatenate(owner))
        checker, plain = self._cloth_colours()
        if self.n_corners:
            grid = [np.tile(np.float32(GRID_COLOUR), (self.n_grid_corners, 1))]
            self._queue(self.mesh_checker, np.concatenate(grid + colours + checker))
            self._queue(self.mesh_plain, np.concatenate(grid + colours + plain))
        self._queue(self.colour, np.tile(np.float32(PARTICLE_COLOUR), (self.simulation.system.n, 1)))
        #: rows of ``[R (row-major), centre]`` per obstacle [m], the kernel's pose input
        self.poses = np.zeros((max(len(self.obstacles), 1), 12), np.float32)
        self._moving = [k for k, o in enumerate(self.obstacles) if o.moving]
        for k, obstacle in enumerate(self.obstacles):
            self._set_pose(k, 0.0)

    def _build_grid(self, extent: float) -> None:
        # lines on every plane every 0.25 m (or a tenth of the scene), so the ground shows where things are
        segments, axes = [], []
        for obstacle in self.obstacles:
            if obstacle.type != "plane":
                continue
            p, _, _ = obstacle_mesh(obstacle, extent)   # the square drawn for the plane, body frame
            u, v = (p[1] - p[0]) / 2, (p[3] - p[0]) / 2
            half = float(np.linalg.norm(u))
            u, v = u / half, v / half
            step = max(0.25, 0.1 * extent)
            lift = 1e-3 * extent * obstacle.axis  # just above the surface
            for a in np.arange(-np.floor(half / step), np.floor(half / step) + 1) * step:
                segments += [obstacle.center + lift + a * u - half * v, obstacle.center + lift + a * u + half * v,
                             obstacle.center + lift + a * v - half * u, obstacle.center + lift + a * v + half * u]
                axes += [obstacle.axis, obstacle.axis]
        self.n_grid = len(segments)
        #: the grid's segments (end points in pairs [m]) and the normal of the plane each lies on
        self.grid = ti.Vector.field(3, ti.f32, max(self.n_grid, 2))
        self.grid_normal = ti.Vector.field(3, ti.f32, max(self.n_grid // 2, 1))
        #: two triangles a segment, placed by _place_grid for the view
        self.n_grid_corners = 3 * self.n_grid
        self._view = None
        if self.n_grid:
            self._queue(self.grid, np.array(segments))
            self._queue(self.grid_normal, np.array(axes))

    def _queue(self, field, values) -> None:
        values = np.asarray(values)
        assert len(values) == field.shape[0], (len(values), field.shape)
        self._uploads.append((field, values))

    def _upload_all(self) -> None:
        """Fill the queued fields in one launch of :meth:`_upload`."""
        vectors = [(f, v) for f, v in self._uploads if v.ndim == 2]
        scalars = [(f, v) for f, v in self._uploads if v.ndim == 1]
        self._vector_fields, self._scalar_fields = [f for f, _ in vectors], [f for f, _ in scalars]
        self._vector_starts = np.cumsum([0] + [len(v) for _, v in vectors]).tolist()
        self._scalar_starts = np.cumsum([0] + [len(v) for _, v in scalars]).tolist()
        self._upload(np.concatenate([v for _, v in vectors]).astype(np.float32),
                     np.concatenate([v for _, v in scalars]).astype(np.int32))
        del self._uploads

    @ti.kernel
    def _upload(self, vectors: ti.types.ndarray(), scalars: ti.types.ndarray()):
        # every static field of the renderer in one launch: a field's own from_numpy compiles a
        # kernel for each field (about 40 ms each with a warm cache; nine of them for the cape) and
        # puts each field allocated after it into a SNode tree of its own
        for k in ti.static(range(len(self._vector_fields))):
            for i in range(self._vector_fields[k].shape[0]):
                for c in ti.static(range(3)):
                    self._vector_fields[k][i][c] = vectors[self._vector_starts[k] + i, c]
        for k in ti.static(range(len(self._scalar_fields))):
            for i in range(self._scalar_fields[k].shape[0]):
                self._scalar_fields[k][i] = scalars[self._scalar_starts[k] + i]

    def _cloth_colours(self):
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
        return checker, plain

    def _set_pose(self, k: int, t: float) -> None:
        pose = self.obstacles[k].pose_at(t)
        self.poses[k, :9] = pose.rotation.reshape(-1)
        self.poses[k, 9:] = pose.center

    # -- the per-frame kernel -----------------------------------------------------------

    @ti.kernel
    def _update(self, poses: ti.types.ndarray(), pinned: ti.types.ndarray()):
        # one launch a frame (through sandbox.kernels.Launch: the system's fields are compile-time
        # constants, the count of pinned particles comes back in ``pinned``); each top-level loop
        # sees the previous one's writes
        x, inv_mass = ti.static(self.simulation.system.x, self.simulation.system.inv_mass)
        self.centre_field[None] = ti.Vector.zero(ti.f32, 3)
        ti.loop_config(serialize=self.serial)
        for p in range(self.n):  # a range-for: loop_config has no effect on a struct-for
            self.pos[p] = ti.cast(x[p], ti.f32)
            self.centre_field[None] += self.pos[p] / self.n
        for g in ti.static(range(len(self.grids))):
            first, nx, ny = ti.static(self.grids[g])
            ti.loop_config(serialize=self.serial)
            for k in range(nx * ny):
                # central differences on the grid: n = (x_right - x_left) x (x_up - x_down)
                i, j = k % nx, k // nx
                left = first + j * nx + ti.max(i - 1, 0)
                right = first + j * nx + ti.min(i + 1, nx - 1)
                up = first + ti.max(j - 1, 0) * nx + i
                down = first + ti.min(j + 1, ny - 1) * nx + i
                n = (self.pos[right] - self.pos[left]).cross(self.pos[up] - self.pos[down])
                length = n.norm()
                self.normal[first + k] = n / length if length > 1e-12 else ti.Vector([0.0, 0.0, 1.0])
        if ti.static(self.n_obstacle_corners > 0):
            ti.loop_config(serialize=self.serial)
            for k in range(self.n_obstacle_corners):
                # x_world = centre + R q_body
                o = self.obstacle_of[k]
                rotation = ti.Matrix([[poses[o, 3 * r + c] for c in ti.static(range(3))]
                                      for r in ti.static(range(3))])
                centre = ti.Vector([poses[o, 9], poses[o, 10], poses[o, 11]])
                self.mesh_pos[self.n_grid_corners + k] = centre + rotation @ self.obstacle_body[k]
                self.mesh_normal[self.n_grid_corners + k] = rotation @ self.obstacle_body_normal[k]
        if ti.static(self.n_triangles > 0):
            ti.loop_config(serialize=self.serial)
            for k in range(3 * self.n_triangles):
                corner = self.triangles[k]
                if ti.static(self.tearing):
                    if self._torn(k - k % 3):
                        corner = self.triangles[k - k % 3]   # all three corners on one point: not drawn
                self.mesh_pos[self.first_cloth_corner + k] = self.pos[corner]
                self.mesh_normal[self.first_cloth_corner + k] = self.normal[corner]
        count = 0
        ti.loop_config(serialize=self.serial)
        for p in range(self.n):
            if inv_mass[p] == 0:
                self.pinned[ti.atomic_add(count, 1)] = self.pos[p]
        pinned[0] = count

    @ti.func
    def _torn(self, first):
        alive = ti.static(self.simulation.system.spring_alive)
        torn = False
        for e in ti.static(range(3)):
            s = self.edge_springs[first + e]
            if s >= 0 and alive[s] == 0:
                torn = True
        return torn

    @ti.kernel
    def _place_grid(self, view: ti.types.ndarray()):
        # each segment as a quad facing the eye, ``view[6]`` x its depth wide on either side (half a pixel
        # there) and lifted as much above its plane, so that the plane hides none of it; a part nearer
        # than ``view[7]`` (behind the eye, say) is cut off, as a rasteriser clips it
        eye = ti.Vector([view[0], view[1], view[2]])
        forward = ti.Vector([view[3], view[4], view[5]])
        half, near = view[6], view[7]
        for s in range(self.n_grid // 2):
            a, b, n = self.grid[2 * s], self.grid[2 * s + 1], self.grid_normal[s]
            da, db = (a - eye).dot(forward), (b - eye).dot(forward)
            if da < near and db < near:
                b = a  # all behind: six corners on one point, nothing drawn
                da, db = near, near
            elif da < near:
                a = a + (b - a) * (near - da) / (db - da)
                da = near
            elif db < near:
                b = b + (a - b) * (near - db) / (da - db)
                db = near
            d = b - a
            wa, wb = d.cross(eye - a), d.cross(eye - b)
            sa = wa * (half * da / ti.max(wa.norm(), 1e-12))  # (a view along the line: no width, none drawn)
            sb = wb * (half * db / ti.max(wb.norm(), 1e-12))
            ua, ub = a + n * (half * da), b + n * (half * db)
            corners = ti.static((0, 1, 2, 0, 2, 3))
            quad = [ua - sa, ua + sa, ub + sb, ub - sb]
            for k in ti.static(range(6)):
                self.mesh_pos[6 * s + k] = quad[corners[k]]
                self.mesh_normal[6 * s + k] = n

    def place_grid(self, camera, height_px: int) -> None:
        """Lay the grid's quads out for ``camera`` (an :class:`~sandbox.viewer.camera.OrbitCamera`) in a
        view ``height_px`` pixels high: lines a pixel wide, as GGUI draws its own (a launch when the view
        has changed)."""
        if not self.n_grid:
            return
        forward, _, _ = camera.basis()
        eye = camera.target - camera.distance * forward
        half = 0.5 * GRID_PX * camera.metres_per_pixel(height_px) / camera.distance  # per metre of depth
        view = (*eye, *forward, half, 1e-3 * camera.distance)
        if view != self._view:
            self._view = view
            self._launch_grid(np.array(view, np.float32))

    def update(self) -> None:
        """Read the simulation's current state into the draw fields (one kernel launch)."""
        for k in self._moving:
            self._set_pose(k, self.simulation.system.time)
        self._launch_update(self.poses, self._pinned_count)
        self.n_pinned = int(self._pinned_count[0])
        if self.trail is not None:
            self.trail.update()

    def centre(self) -> np.ndarray:
        """The mean particle position [m] at the last :meth:`update`."""
        return self.centre_field[None].to_numpy().astype(np.float64)

    def followed(self) -> tuple | None:
        """What the scene's camera follows (``camera.follow``): ``(point, rotation or None)``, or None.

        ``true``: the particles' centre; an obstacle's name: that obstacle's pose (a camera that
        rides along with it).
        """
        spec = self.simulation.scene.camera
        follow = spec.follow if spec is not None else False
        if follow is True:
            return self.centre(), None
        if follow:
            pose = next(o for o in self.obstacles if o.name == follow).pose_at(self.simulation.system.time)
            return pose.center, pose.rotation
        return None

    # -- drawing ------------------------------------------------------------------------

    def draw(self, scene, options: DrawOptions, camera, marker=None, height_px: int = REFERENCE_HEIGHT_PX) -> None:
        """Add the simulation to a ``ti.ui.Scene`` (call :meth:`update` first).

        Args:
            scene: the GGUI scene, camera already set.
            options: what to draw.
            camera: the :class:`~sandbox.viewer.camera.OrbitCamera` (the lights sit relative to it).
            marker: a point to highlight [m] (the particle under the mouse), or None.
            height_px: the view's height [px] (the grid's lines are a pixel wide).
        """
        forward, right, up = camera.basis()
        eye = camera.target - camera.distance * forward
        scene.ambient_light(AMBIENT)
        for (r, u, b), colour in (KEY_LIGHT, FILL_LIGHT):
            pos = eye + camera.distance * (r * right + u * up - b * forward)
            scene.point_light(pos=tuple(float(c) for c in pos), color=colour)
        px = camera.metres_per_pixel(REFERENCE_HEIGHT_PX)  # [m] per pixel of a 720 px frame
        # one draw call for the solid soup: the grid and the obstacles, then the cloths when shown
        self.place_grid(camera, height_px)
        cloth = self.n_triangles and options.mesh
        count = self.first_cloth_corner + (3 * self.n_triangles if cloth else 0)
        if count:
            scene.mesh(self.mesh_pos, normals=self.mesh_normal, vertex_count=count, two_sided=True,
                       per_vertex_color=self.mesh_checker if options.checker else self.mesh_plain)
        if self.n_triangles and options.wireframe:
            # normals given: without them GGUI computes some, and its kernel cannot take numpy indices
            scene.mesh(self.pos, indices=self.triangles, normals=self.normal, color=(0.08, 0.08, 0.08),
                       show_wireframe=True)
        if self.n_springs:
            if options.springs:
                scene.lines(self.pos, width=1.0, indices=self.spring_indices, color=SPRING_COLOUR)
            else:
                for body in self.loose:  # free-form bodies always show their springs
                    if body.n_springs:
                        scene.lines(self.pos, width=2.0, indices=self.spring_indices, color=SPRING_COLOUR,
                                    index_offset=2 * body.first_spring, index_count=2 * body.n_springs)
        if options.particles:
            scene.particles(self.pos, radius=max(self.radius, PARTICLE_PX * px), per_vertex_color=self.colour)
        for body in self.loose:
            scene.particles(self.pos, radius=LOOSE_PARTICLE_PX * px, per_vertex_color=self.colour,
                            index_offset=body.first_particle, index_count=body.n)
        if options.pins and self.n_pinned:
            # no bigger than a third of the cloth's spacing: a pinned edge stays a row of dots
            radius = min(PIN_PX * px, 0.33 * self.spacing) if self.spacing > 0 else PIN_PX * px
            scene.particles(self.pinned, radius=radius, color=PIN_COLOUR, index_count=self.n_pinned)
        if marker is not None:
            self.marker[0] = ti.Vector([float(c) for c in marker])
            scene.particles(self.marker, radius=MARKER_PX * px, color=MARKER_COLOUR)
        if self.trail is not None:
            self.trail.draw(scene)


@ti.kernel
def _rgb8(src: ti.types.ndarray(dtype=ti.f32, ndim=3), dst: ti.types.ndarray(dtype=ti.u8, ndim=3)):
    # dst[h - 1 - j, col] = 255 clamp(src[col, j]) + 1/2, rounded down; GGUI's image is column-major and
    # bottom-up. Read in order, each thread fills whole columns of dst: beside a busy ffmpeg 10 ms a
    # 1280x720 frame against 15 for 16 x 16 tiles; alone, 4-7 against 3 (numpy: 11-16). Any float input;
    # the export takes GGUI's 8-bit steps faster, with sandbox.viewer.video.frame_into
    h, w = dst.shape[0], dst.shape[1]
    for col, j in ti.ndrange(w, h):
        for c in ti.static(range(3)):
            value = ti.min(ti.max(src[col, j, c], 0.0), 1.0) * 255.0 + 0.5
            dst[h - 1 - j, col, c] = ti.cast(value, ti.u8)


def image_into(buffer: np.ndarray, out: np.ndarray) -> np.ndarray:
    """:func:`~sandbox.viewer.video.image_from_buffer` written into ``out`` (``h x w x 3`` uint8), one kernel."""
    _rgb8(buffer, out)
    return out
