"""Mesh export for rendering elsewhere: one OBJ per frame, or one USD file with time samples.

Cloths become triangle meshes with a vertex normal (the area-weighted mean of the normals of
the triangles around it) and UVs ``(i / (nx - 1), 1 - j / (ny - 1))`` on the grid, so a checker
texture lands as in the viewer; particle bodies become points (OBJ: vertices and a line per
spring; USD: ``UsdGeom.Points`` and linear ``BasisCurves``). Positions are in metres, y up.
Frames fall at ``k / fps`` (the step is adjusted as ``render`` does).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = ["MeshPart", "mesh_parts", "vertex_normals", "ObjWriter", "UsdWriter", "FORMATS"]


@dataclass(frozen=True)
class MeshPart:
    """One body of the scene as a mesh: its particles, triangles (cloth) or segments (springs)."""

    name: str
    particles: np.ndarray          # (P,) global particle indices
    triangles: np.ndarray | None   # (T, 3) indices into ``particles``; None for particle bodies
    uvs: np.ndarray | None         # (P, 2) for cloths
    segments: np.ndarray           # (S, 2) indices into ``particles``


def _safe_name(name: str, taken: set) -> str:
    base = "".join(c if c.isalnum() or c == "_" else "_" for c in name) or "body"
    base = base if base[0].isalpha() else f"b_{base}"
    unique, k = base, 1
    while unique in taken:
        k += 1
        unique = f"{base}_{k}"
    taken.add(unique)
    return unique


def mesh_parts(system) -> list[MeshPart]:
    """The meshes of ``system``'s bodies, from the built layout (see :mod:`sandbox.build`)."""
    parts, taken = [], set()
    springs = system.arrays.springs
    for body in system.bodies:
        first, count = body.first_particle, body.n
        particles = np.arange(first, first + count)
        own = springs[body.first_spring:body.first_spring + body.n_springs] - first
        if body.grid is not None:
            nx, ny = body.grid
            i, j = np.meshgrid(np.arange(nx), np.arange(ny))  # row-major from the top-left corner
            uvs = np.stack([i.reshape(-1) / max(nx - 1, 1), 1.0 - j.reshape(-1) / max(ny - 1, 1)], axis=1)
            parts.append(MeshPart(_safe_name(body.name, taken), particles, body.triangles - first, uvs,
                                  np.zeros((0, 2), np.int64)))
        else:
            parts.append(MeshPart(_safe_name(body.name, taken), particles, None, None, own))
    return parts


def vertex_normals(points: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Unit vertex normals: the sum of the (area-weighted) normals of the triangles at each vertex."""
    a, b, c = (points[triangles[:, k]] for k in range(3))
    face = np.cross(b - a, c - a)  # length: twice the area, so larger triangles weigh more
    normals = np.zeros_like(points)
    for k in range(3):
        np.add.at(normals, triangles[:, k], face)
    length = np.linalg.norm(normals, axis=1, keepdims=True)
    return np.divide(normals, length, out=np.tile([0.0, 0.0, 1.0], (len(points), 1)), where=length > 1e-12)


class ObjWriter:
    """``frame_00000.obj``, ``frame_00001.obj``, ... in a folder, one per frame."""

    suffix = ".obj"

    def __init__(self, folder: Path, parts: list[MeshPart], fps: float, overwrite: bool = False):
        self.folder, self.parts, self.written = Path(folder), parts, 0
        self.folder.mkdir(parents=True, exist_ok=True)
        if overwrite:
            for old in self.folder.glob("frame_*.obj"):
                old.unlink()

    def frame(self, k: int, time: float, positions: np.ndarray) -> None:
        lines = [f"# cloth-sandbox frame {k}, t = {time:.9g} s, metres, y up"]
        base = 1  # OBJ indices are 1-based and global to the file
        for part in self.parts:
            points = positions[part.particles]
            lines.append(f"o {part.name}")
            lines += [f"v {x:.9g} {y:.9g} {z:.9g}" for x, y, z in points]
            if part.triangles is not None:
                lines += [f"vt {u:.9g} {v:.9g}" for u, v in part.uvs]
                lines += [f"vn {x:.6f} {y:.6f} {z:.6f}" for x, y, z in vertex_normals(points, part.triangles)]
                lines += ["f " + " ".join(f"{q}/{q}/{q}" for q in tri + base) for tri in part.triangles]
            lines += [f"l {a} {b}" for a, b in part.segments + base]
            base += len(points)
        (self.folder / f"frame_{k:05d}.obj").write_text("\n".join(lines) + "\n")
        self.written += 1

    def close(self) -> str:
        return f"{self.written} OBJ files to {self.folder}"


class UsdWriter:
    """One USD stage with a time sample per frame (``usd-core``, the ``usd`` extra)."""

    suffix = ".usd"

    def __init__(self, path: Path, parts: list[MeshPart], fps: float, overwrite: bool = False):
        from .common import require

        require("pxr", "usd", "USD export")
        from pxr import Sdf, Usd, UsdGeom, Vt

        self.path, self.parts, self.written = Path(path), parts, 0
        self._Vt, self._Sdf = Vt, Sdf
        self.stage = Usd.Stage.CreateNew(str(self.path))
        self.stage.SetTimeCodesPerSecond(fps)
        self.stage.SetFramesPerSecond(fps)
        self.stage.SetStartTimeCode(0)
        UsdGeom.SetStageUpAxis(self.stage, UsdGeom.Tokens.y)
        UsdGeom.SetStageMetersPerUnit(self.stage, 1.0)
        root = UsdGeom.Xform.Define(self.stage, "/Scene")
        self.stage.SetDefaultPrim(root.GetPrim())
        self.prims = []
        for part in parts:
            if part.triangles is not None:
                mesh = UsdGeom.Mesh.Define(self.stage, f"/Scene/{part.name}")
                mesh.CreateFaceVertexCountsAttr(Vt.IntArray([3] * len(part.triangles)))
                mesh.CreateFaceVertexIndicesAttr(Vt.IntArray(part.triangles.reshape(-1).tolist()))
                mesh.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
                mesh.CreateDoubleSidedAttr(True)
                st = UsdGeom.PrimvarsAPI(mesh).CreatePrimvar("st", Sdf.ValueTypeNames.TexCoord2fArray,
                                                            UsdGeom.Tokens.vertex)
                st.Set(Vt.Vec2fArray.FromNumpy(part.uvs.astype(np.float32)))
                mesh.SetNormalsInterpolation(UsdGeom.Tokens.vertex)
                self.prims.append(mesh)
            else:
                points = UsdGeom.Points.Define(self.stage, f"/Scene/{part.name}")
                points.CreateWidthsAttr(Vt.FloatArray([0.05] * len(part.particles)))
                curves = None
                if len(part.segments):
                    curves = UsdGeom.BasisCurves.Define(self.stage, f"/Scene/{part.name}_springs")
                    curves.CreateTypeAttr(UsdGeom.Tokens.linear)
                    curves.CreateCurveVertexCountsAttr(Vt.IntArray([2] * len(part.segments)))
                    curves.CreateWidthsAttr(Vt.FloatArray([0.01]))
                    curves.SetWidthsInterpolation(UsdGeom.Tokens.constant)
                self.prims.append((points, curves))

    def frame(self, k: int, time: float, positions: np.ndarray) -> None:
        Vt = self._Vt
        for part, prim in zip(self.parts, self.prims):
            points = positions[part.particles]
            if part.triangles is not None:
                prim.GetPointsAttr().Set(Vt.Vec3fArray.FromNumpy(points.astype(np.float32)), k)
                normals = vertex_normals(points, part.triangles).astype(np.float32)
                prim.GetNormalsAttr().Set(Vt.Vec3fArray.FromNumpy(normals), k)
            else:
                cloud, curves = prim
                cloud.GetPointsAttr().Set(Vt.Vec3fArray.FromNumpy(points.astype(np.float32)), k)
                if curves is not None:
                    ends = points[part.segments.reshape(-1)].astype(np.float32)
                    curves.GetPointsAttr().Set(Vt.Vec3fArray.FromNumpy(ends), k)
        self.stage.SetEndTimeCode(k)
        self.written += 1

    def close(self) -> str:
        self.stage.GetRootLayer().Save()
        return f"{self.path} ({self.written} time samples)"


#: ``--format`` → writer
FORMATS = {"obj": ObjWriter, "usd": UsdWriter}
