"""A constraint plugin: every free particle stays on or above a sloped plane (docs/plugins.md, example 4).

The plane is ``n . x >= offset`` with the unit normal ``n``. One relaxation pass moves each
particle below it straight back along ``n``; a particle touches no other, so the pass is
race-free and both relaxation methods are the same. Use it as
``constraints: [{type: ./sloped_plane.py, normal: [0.2, 1, 0], offset: 0}]``.
"""

import math

import taichi as ti
from pydantic import BaseModel, ConfigDict, Field

import sandbox
from sandbox import runtime


class SlopedPlaneParams(BaseModel):
    """Scene keys of ``{type: sloped_plane}``: lists in YAML, so ``list[float]``, not a tuple."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)
    normal: list[float] = Field([0.0, 1.0, 0.0], min_length=3, max_length=3, description="plane normal")
    offset: float = Field(0.0, description="n . x of the plane [m] (n normalised)")


@sandbox.register_constraint("sloped_plane")
@ti.data_oriented
class SlopedPlane(sandbox.Constraint):
    """Particles stay on or above the plane n . x >= offset."""

    params_model = SlopedPlaneParams
    fused = True                              # start/relax/finish/worst compile into the step
    uses_x_start = False
    methods = ("gauss_seidel", "jacobi")

    def __init__(self, normal=(0.0, 1.0, 0.0), offset=0.0):
        length = math.sqrt(sum(c * c for c in normal))
        if length == 0:
            raise ValueError("the plane's normal must not be zero")
        self.normal = [c / length for c in normal]
        self.offset = float(offset)

    def bind(self, system, method="gauss_seidel", omega=1.0):
        super().bind(system, method, omega)    # sets self.system, self.method, self.omega
        self.plane = ti.field(system.dtype, 4)  # runtime values live in fields
        runtime.upload(self.plane, [*self.normal, self.offset])  # filled once every field is declared

    @ti.func
    def _depth(self, p):
        n = ti.Vector([self.plane[0], self.plane[1], self.plane[2]])
        return self.plane[3] - n.dot(self.system.x[p]), n

    @ti.func
    def relax(self, dt):
        ti.loop_config(serialize=self.system.serial)
        for p in range(self.system.n):
            depth, n = self._depth(p)
            if self.system.inv_mass[p] > 0 and depth > 0:   # pinned particles never move
                self.system.x[p] += depth * n

    @ti.func
    def worst(self):
        worst = 0.0
        for p in range(self.system.n):
            if self.system.inv_mass[p] > 0:
                ti.atomic_max(worst, self._depth(p)[0])
        return worst
