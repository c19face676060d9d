"""Obstacle collision: a repulsion force, position projection and Coulomb friction.

Both mechanisms of the lecture, each switchable per obstacle:

- **repulsion**: a penalty force along the outward normal ``n`` of the
  surface, ``f = m (stiffness * depth - damping * v_n) n`` while a particle is
  closer than ``margin`` (``depth = margin - distance``, ``v_n`` the approach
  speed relative to the surface, the force never pulls). It is a
  :class:`~sandbox.ForceTerm`, so every acceleration evaluation (each RK stage)
  sees it.
- **projection**: in every relaxation pass a particle inside the margin is
  pushed out along the normal. After the passes, **friction** removes the
  tangential motion relative to the surface, limited Coulomb-style by
  ``friction`` times the total normal push of the step (static friction when
  the cone holds, kinetic otherwise): for a particle resting under gravity
  the push is ``g dt^2`` per step, which gives a deceleration ``friction g``.

Geometry is evaluated in each obstacle's body frame, ``q = R^T (x - c)``, so a
turning box stays a box. Moving obstacles take their pose at the end of the
step for the forces and the projection; friction compares against their
pose at the start (the surface carries resting particles along). The force
therefore does not follow a moving obstacle within the step: near a moving
obstacle every integrator is first order in time (static obstacles are not
affected).
"""

import numpy as np
import taichi as ti

from . import runtime
from .constraint import Constraint
from .obstacles import BOX, CAPSULE, PLANE, SPHERE
from .forces import ForceTerm
from .kernels import dot3, mat_t_vec, mat_vec, norm3, zeros

__all__ = ["Collision"]


@ti.data_oriented
class Collision(Constraint, ForceTerm):
    """Collision with the scene's obstacles: repulsion force, projection, Coulomb friction.

    A core part, not a plugin: the simulation adds it, last, when the scene has obstacles
    (it builds the :class:`~sandbox.obstacles.Obstacle` list and passes it in). Each particle
    is pushed out of each obstacle on its own, so Gauss–Seidel and Jacobi passes are the same.

    Args:
        obstacles: :class:`~sandbox.obstacles.Obstacle` objects.
    """

    name = "collision"
    methods = ("gauss_seidel", "jacobi")

    def __init__(self, obstacles=()):
        self.obstacles = list(obstacles)

    # -- set-up ---------------------------------------------------------------

    def bind(self, system, method: str = "gauss_seidel", omega: float = 1.0) -> None:
        super().bind(system, method, omega)
        obs, fp = self.obstacles, system.dtype
        m = max(len(obs), 1)
        self.count = len(obs)
        self.kinds = [o.kind for o in obs]
        self.axes = [[float(c) for c in o.axis] for o in obs]
        self.halves = [[float(c) for c in o.half] for o in obs]
        self.radii = [float(o.radius) for o in obs]
        self.projecting = [bool(o.spec.projection) for o in obs]
        # a static obstacle keeps its body frame aligned with the world: no rotation in its kernel code
        self.turning = [o.moving for o in obs]
        # without friction there is nothing to record per particle, and no start positions to keep
        self.has_friction = any(o.spec.projection and o.spec.friction > 0 for o in obs)
        self.uses_x_start = self.has_friction
        # the pose at t = 0 and, for moving obstacles, their slot in system.kinematics
        self.center0 = ti.Vector.field(3, fp, m)
        kinematics = system.kinematics
        self.slots = [kinematics.index(o.path) if o.moving else -1 for o in obs]
        self.center, self.center_prev = ti.Vector.field(3, fp, m), ti.Vector.field(3, fp, m)
        self.rot, self.rot_prev = ti.Matrix.field(3, 3, fp, m), ti.Matrix.field(3, 3, fp, m)
        self.margin = ti.field(fp, m)
        self.stiffness, self.damping, self.friction = ti.field(fp, m), ti.field(fp, m), ti.field(fp, m)
        self.inv_dt = ti.field(fp, ())
        # per particle and step: total normal push of the projection, and the obstacle touched
        self.push = ti.field(fp, system.n)
        self.contact = ti.field(ti.i32, system.n)
        if obs and any(o.spec.stiffness > 0 or o.spec.damping > 0 for o in obs):
            system.force_terms.append(self)
        self._upload()

    def _upload(self) -> None:
        # per obstacle: margin, stiffness, damping, friction, centre at t = 0, and its pose then (centre,
        # rotation) as the pose of the step before too; no particle in contact
        obs, up = self.obstacles, runtime.upload
        if obs:
            specs, poses = [o.spec for o in obs], [o.pose_at(0.0) for o in obs]
            for field, key in ((self.margin, "margin"), (self.stiffness, "stiffness"), (self.damping, "damping"),
                               (self.friction, "friction")):
                up(field, np.array([getattr(spec, key) for spec in specs], dtype=float))
            centres = np.array([pose.center for pose in poses], dtype=float)
            rotations = np.array([np.asarray(pose.rotation) for pose in poses], dtype=float)
            up(self.center0, np.array([o.center for o in obs], dtype=float))
            up(self.center, centres)
            up(self.center_prev, centres)
            up(self.rot, rotations)
            up(self.rot_prev, rotations)
        up(self.contact, np.full(self.system.n, -1))

    # -- geometry -------------------------------------------------------------

    @ti.func
    def _distance(self, o: ti.template(), q):
        """Signed distance and outward normal in the body frame, packed as (n_x, n_y, n_z, d).

        ``o`` is a compile-time index: each obstacle's kernel code is its own shape's alone.
        """
        # the shape is fixed for the run: its numbers are compile-time constants
        kind, radius = ti.static(self.kinds[o], self.radii[o])
        axis = ti.Vector(ti.static(self.axes[o]), dt=self.system.dtype)
        half = ti.Vector(ti.static(self.halves[o]), dt=self.system.dtype)
        n = ti.Vector([0.0, 1.0, 0.0], dt=self.system.dtype)
        d = ti.cast(0.0, self.system.dtype)
        if ti.static(kind == SPHERE):
            length = norm3(q)
            d = length - radius
            if length > 1e-12:
                n = q / length
        elif ti.static(kind == PLANE):
            n = axis
            d = dot3(q, axis)
        elif ti.static(kind == BOX):
            e = ti.abs(q) - half
            outside = ti.max(e, 0.0)
            length = norm3(outside)
            if length > 0:
                d = length
                n = (q - ti.math.clamp(q, -half, half)) / length
            else:  # inside: leave through the nearest face
                c = 0
                for k in ti.static(range(1, 3)):
                    if e[k] > e[c]:
                        c = k
                d = e[c]
                n = zeros(self.system.dtype, 3)
                n[c] = 1.0 if q[c] >= 0 else -1.0
        elif ti.static(kind == CAPSULE):
            s = ti.math.clamp(dot3(q, axis), -half[0], half[0])
            r = q - s * axis
            length = norm3(r)
            d = length - radius
            if length > 1e-12:
                n = r / length
        return ti.Vector([n[0], n[1], n[2], d], dt=self.system.dtype)

    @ti.func
    def _body(self, o: ti.template(), x):
        """World point ``x`` in obstacle ``o``'s body frame, ``q = R^T (x - c)``."""
        q = x - self.center[o]
        if ti.static(self.turning[o]):
            q = mat_t_vec(self.rot[o], q)
        return q

    @ti.func
    def _world(self, o: ti.template(), d):
        """Body-frame direction ``d`` in the world, ``R d``."""
        out = d
        if ti.static(self.turning[o]):
            out = mat_vec(self.rot[o], d)
        return out

    # -- repulsion force (a fused ForceTerm) --------------------------------------------

    @ti.func
    def acceleration(self, x, v, p, t):
        acc = zeros(self.system.dtype, 3)
        for o in ti.static(range(self.count)):
            q = self._body(o, x[p])
            nd = self._distance(o, q)
            depth = self.margin[o] - nd[3]
            if depth > 0:
                n = self._world(o, ti.Vector([nd[0], nd[1], nd[2]]))
                # velocity of the surface point under the particle over the step
                u = (x[p] - (self.center_prev[o] + mat_vec(self.rot_prev[o], q))) * self.inv_dt[None]
                # f / m = (stiffness depth - damping v_n) n, never pulling
                fn = self.stiffness[o] * depth - self.damping[o] * dot3(v[p] - u, n)
                if fn > 0:
                    acc += fn * n
        return acc

    # -- projection and friction (fused) -------------------------------------------------

    fused = True

    @ti.func
    def start(self, dt):
        """The obstacles' poses at the start and the end of the step; per-step records cleared."""
        self.inv_dt[None] = 1.0 / dt
        rot, off = ti.static(self.system.kinematics.rot, self.system.kinematics.off)
        for o in ti.static(range(self.count)):
            if ti.static(self.slots[o] >= 0):
                g = ti.static(self.slots[o])
                # an obstacle's pose: centre R c0 + d, rotation R (see Obstacle.pose_at)
                self.rot_prev[o] = rot[0, g]
                self.center_prev[o] = mat_vec(rot[0, g], self.center0[o]) + off[0, g]
                self.rot[o] = rot[1, g]
                self.center[o] = mat_vec(rot[1, g], self.center0[o]) + off[1, g]
        if ti.static(self.has_friction):
            ti.loop_config(serialize=self.system.serial)
            for p in range(self.system.n):
                self.push[p] = 0.0
                self.contact[p] = -1

    # each particle is pushed out of each obstacle on its own: the projection is particle-local
    particle_local = True

    @ti.func
    def relax(self, dt):
        for o in ti.static(range(self.count)):
            if ti.static(self.projecting[o]):
                ti.loop_config(serialize=self.system.serial)
                for p in range(self.system.n):
                    self._project(o, p)

    @ti.func
    def relax_particle(self, p, dt):
        for o in ti.static(range(self.count)):
            if ti.static(self.projecting[o]):
                self._project(o, p)

    @ti.func
    def _project(self, o: ti.template(), p):
        x = ti.static(self.system.x)
        if self.system.inv_mass[p] > 0:
            nd = self._distance(o, self._body(o, x[p]))
            depth = self.margin[o] - nd[3]
            if depth > 0:  # out along the normal, onto the margin
                x[p] += self._world(o, depth * ti.Vector([nd[0], nd[1], nd[2]]))
                if ti.static(self.has_friction):
                    self.push[p] += depth
                    self.contact[p] = o

    @ti.func
    def finish(self, dt, x_start: ti.template()):
        if ti.static(self.has_friction):  # (contacts are recorded only with friction)
            ti.loop_config(serialize=self.system.serial)
            for p in range(self.system.n):
                self.finish_particle(p, dt, x_start)

    @ti.func
    def finish_particle(self, p, dt, x_start: ti.template()):
        x = ti.static(self.system.x)
        if ti.static(self.has_friction):
            touched = self.contact[p]
            for o in ti.static(range(self.count)):
                if touched == o and self.friction[o] > 0:
                    q = mat_t_vec(self.rot[o], x[p] - self.center[o])
                    nd = self._distance(o, q)
                    n = ti.Vector([nd[0], nd[1], nd[2]])
                    # displacement over the step relative to the surface, in the body frame
                    step = q - mat_t_vec(self.rot_prev[o], x_start[p] - self.center_prev[o])
                    tangential = step - dot3(step, n) * n
                    length = norm3(tangential)
                    cone = self.friction[o] * self.push[p]
                    if length > 0:
                        q -= tangential * ti.min(cone / length, 1.0)  # static inside the cone, else kinetic
                        nd = self._distance(o, q)
                        depth = self.margin[o] - nd[3]
                        if depth > 0:
                            q += depth * ti.Vector([nd[0], nd[1], nd[2]])
                        x[p] = self.center[o] + mat_vec(self.rot[o], q)

    @ti.func
    def worst(self):
        """The deepest penetration of the margin by a free particle [m]."""
        worst = 0.0
        x = ti.static(self.system.x)
        for p in range(self.system.n):
            if self.system.inv_mass[p] > 0:
                for o in ti.static(range(self.count)):
                    if ti.static(self.projecting[o]):
                        ti.atomic_max(worst, self.margin[o] - self._distance(o, self._body(o, x[p]))[3])
        return worst
