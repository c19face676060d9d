"""A box that particles cannot leave: ``lower <= x <= upper`` per axis (a constraint by entry point)."""

import taichi as ti
from pydantic import BaseModel, ConfigDict, Field

import sandbox
from sandbox import runtime


class BoxParams(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)
    lower: list[float] = Field([-1.0, 0.0, -1.0], min_length=3, max_length=3, description="lower corner [m]")
    upper: list[float] = Field([1.0, 2.0, 1.0], min_length=3, max_length=3, description="upper corner [m]")


@ti.data_oriented
class Box(sandbox.Constraint):
    """Particles stay inside the box lower <= x <= upper."""

    params_model = BoxParams
    fused = True
    uses_x_start = False
    methods = ("gauss_seidel", "jacobi")

    def __init__(self, lower=(-1.0, 0.0, -1.0), upper=(1.0, 2.0, 1.0)):
        self.lower, self.upper = list(lower), list(upper)

    @classmethod
    def check_scene(cls, params, bodies):
        return [(("upper", k), f"upper {params.upper[k]} must exceed lower {params.lower[k]}")
                for k in range(3) if params.upper[k] <= params.lower[k]]

    def bind(self, system, method="gauss_seidel", omega=1.0):
        super().bind(system, method, omega)
        self.corners = ti.Vector.field(3, system.dtype, 2)
        corners = system.to_float([self.lower, self.upper])
        runtime.write(lambda: self.corners.from_numpy(corners))

    @ti.func
    def relax(self, dt):
        ti.loop_config(serialize=self.system.serial)
        for p in range(self.system.n):
            if self.system.inv_mass[p] > 0:  # clamp into the box; pinned particles stay where they are
                self.system.x[p] = ti.min(ti.max(self.system.x[p], self.corners[0]), self.corners[1])

    @ti.func
    def worst(self):
        worst = 0.0
        for p in range(self.system.n):
            if self.system.inv_mass[p] > 0:
                outside = ti.max(self.corners[0] - self.system.x[p], self.system.x[p] - self.corners[1])
                ti.atomic_max(worst, outside.max())
        return worst
