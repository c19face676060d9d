"""How much a cloth looks like cloth: fold and drape measures of a triangle mesh.

A flat sheet, however it swings, has every triangle parallel to its neighbours.
Two numbers tell a board from a cloth in one frame:

- the **mean dihedral angle** [deg]: the angle between the normals of the two
  triangles that share an edge, averaged over the mesh's interior edges (folds
  and drape make it large; note it scales with the edge length, so it is quoted
  at a scene's shipped resolution);
- the **normal spread** ``1 - |mean unit normal|``: 0 for a plane, towards 1
  for a cloth whose faces point every way (draped over a ball, wrapped round a body).
"""

import numpy as np

__all__ = ["triangle_normals", "interior_edges", "mean_dihedral_deg", "normal_spread"]


def triangle_normals(x: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Unit normals (T×3) of ``triangles`` (T×3 indices) at positions ``x`` (N×3)."""
    a, b, c = (x[triangles[:, k]] for k in range(3))
    n = np.cross(b - a, c - a)
    return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)


def interior_edges(triangles: np.ndarray) -> np.ndarray:
    """Pairs (E×2) of triangle indices that share an edge."""
    t = np.asarray(triangles)
    edges = np.sort(np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]]), axis=1)
    owner = np.tile(np.arange(len(t)), 3)
    order = np.lexsort((edges[:, 1], edges[:, 0]))
    e, o = edges[order], owner[order]
    same = np.all(e[1:] == e[:-1], axis=1)
    return np.stack([o[:-1][same], o[1:][same]], axis=1)


def mean_dihedral_deg(x: np.ndarray, triangles: np.ndarray, pairs: np.ndarray | None = None) -> float:
    """Mean angle [deg] between the normals of neighbouring triangles (0 for a flat sheet)."""
    n = triangle_normals(x, triangles)
    pairs = interior_edges(triangles) if pairs is None else pairs
    cos = np.clip(np.einsum("ij,ij->i", n[pairs[:, 0]], n[pairs[:, 1]]), -1.0, 1.0)
    return float(np.degrees(np.arccos(cos)).mean())


def normal_spread(x: np.ndarray, triangles: np.ndarray) -> float:
    """``1 - |mean unit normal|``: 0 for a plane, near 1 when the faces point every way."""
    return float(1.0 - np.linalg.norm(triangle_normals(x, triangles).mean(axis=0)))
