"""Mass properties from geometry: STL meshes (solid, uniform density) and collision primitives.

Primitive inertias are Pinocchio's (`pin.Inertia.From*`); only the cone, which Pinocchio lacks,
and the closed-mesh integral are written here.
"""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
import pinocchio as pin

from dvrk_impedance.model.mechanism import Shape


def read_stl(path: Path) -> np.ndarray:
    """Triangles of an STL file (binary or ASCII) as (n, 3, 3) [file units]."""
    data = path.read_bytes()
    if len(data) >= 84:
        (n,) = struct.unpack_from("<I", data, 80)
        if len(data) == 84 + 50 * n:
            rec = np.frombuffer(
                data,
                dtype=np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")]),
                count=n,
                offset=84,
            )
            return rec["v"].astype(float)
    text = data.decode("ascii", errors="replace")
    verts = [
        [float(x) for x in line.split()[1:4]]
        for line in text.splitlines()
        if line.strip().startswith("vertex")
    ]
    if not verts or len(verts) % 3:
        raise ValueError(f"{path}: not a readable STL file")
    return np.asarray(verts, dtype=float).reshape(-1, 3, 3)


def mesh_inertia(triangles: np.ndarray, mass: float):
    """Solid-body (uniform density) centroid (3,) and inertia about it (3,3) of a closed mesh,
    by signed tetrahedra; None when the mesh is not closed enough to have a volume."""
    a, b, c = triangles[:, 0], triangles[:, 1], triangles[:, 2]
    vol6 = np.einsum("ij,ij->i", a, np.cross(b, c))  # 6 x signed tetra volumes
    volume = vol6.sum() / 6.0
    if volume < 0:  # inward-facing normals throughout: same solid, opposite winding
        vol6, volume = -vol6, -volume
    extent = np.ptp(triangles.reshape(-1, 3), axis=0)
    if volume <= 1e-3 * float(np.prod(np.maximum(extent, 1e-9))):
        return None
    centroid = (vol6[:, None] * (a + b + c)).sum(axis=0) / (24.0 * volume)
    # Second moments of each tetra (origin, a, b, c): sum over vertex pairs.
    s = a + b + c
    second = np.einsum("i,ij,ik->jk", vol6, s, s) + np.einsum("i,ij,ik->jk", vol6, a, a)
    second += np.einsum("i,ij,ik->jk", vol6, b, b) + np.einsum("i,ij,ik->jk", vol6, c, c)
    second /= 120.0  # = integral of r r^T dV
    density = mass / volume
    C = density * second - mass * np.outer(centroid, centroid)
    inertia = np.trace(C) * np.eye(3) - C
    return centroid, inertia


def mesh_bounds(triangles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(low, high) corners (3,) of the axis-aligned bounding box of a mesh."""
    vertices = triangles.reshape(-1, 3)
    return vertices.min(0), vertices.max(0)


def box_inertia(mass: float, extents) -> np.ndarray:
    """(3,3) inertia about the centre of a solid box of full extents (x, y, z) [m]."""
    return pin.Inertia.FromBox(mass, *map(float, extents)).inertia.copy()


def shape_inertia(shape: Shape, mass: float) -> np.ndarray:
    """Inertia (3,3) about the shape's own centroid, in the shape frame (axis along z)."""
    if shape.kind == "box":
        return box_inertia(mass, shape.size)
    if shape.kind == "sphere":
        return pin.Inertia.FromSphere(mass, float(shape.size[0])).inertia.copy()
    r, h = map(float, shape.size)
    if shape.kind == "cylinder":
        return pin.Inertia.FromCylinder(mass, r, h).inertia.copy()
    if shape.kind == "capsule":
        return pin.Inertia.FromCapsule(mass, r, h).inertia.copy()
    # cone (not in Pinocchio), about its centroid h/4 above the base
    ixx = mass * (3.0 / 20.0 * r * r + 3.0 / 80.0 * h * h)
    return np.diag([ixx, ixx, 0.3 * mass * r * r])


def shape_centroid(shape: Shape) -> np.ndarray:
    """(3,) centroid of a shape in the body frame (a cone's lies h/4 above its base)."""
    centroid = shape.pose[:3, 3].copy()
    if shape.kind == "cone":
        centroid = centroid + shape.pose[:3, 2] * (shape.size[1] / 4.0 - shape.size[1] / 2.0)
    return centroid


def shift_inertia(inertia: np.ndarray, mass: float, d: np.ndarray) -> np.ndarray:
    """Parallel-axis theorem: inertia about a point displaced by d from the centre of mass."""
    return pin.Inertia(mass, -np.asarray(d, dtype=float), inertia).matrix()[3:, 3:].copy()
