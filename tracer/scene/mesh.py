"""Triangle meshes from PLY/OBJ files (through trimesh), as host arrays.

Vertices are kept as the file has them: trimesh is asked not to merge or
reorder (``process=False``), so UV seams (vertices duplicated with other UVs)
survive. UV property names ``u/v``, ``s/t`` and ``texture_u/texture_v``,
float or double, faces as ``list uchar int`` or ``uint``, extra properties,
and quads/polygons (triangulated) are all handled by trimesh's readers.
"""
import math
import os
import warnings

import numpy as np

from ..errors import SceneError
from .. import tolerances as tol


def _rotation(deg):
    """Rotation by deg = (rx, ry, rz) degrees about x, then y, then z."""
    rx, ry, rz = (math.radians(a) for a in deg)
    cx, sx, cy, sy, cz, sz = math.cos(rx), math.sin(rx), math.cos(ry), math.sin(ry), math.cos(rz), math.sin(rz)
    Rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    Ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    Rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return Rz @ Ry @ Rx


def world_from_object(transform):
    """3x3 matrix and translation of the shape's transform (scale, rotate, translate)."""
    M = _rotation(transform["rotate"]) @ np.diag(transform["scale"])
    return M, np.asarray(transform["translate"], dtype=np.float64)


def _has_file_normals(mesh):
    # trimesh keeps normals read from the file in its cache; computed ones
    # appear there only after first access, which nothing here does before.
    return "vertex_normals" in mesh._cache.cache


UV_NAMES = (("u", "v"), ("s", "t"), ("texture_u", "texture_v"), ("texture_s", "texture_t"))


def _ply_uv(mesh, n):
    """UVs from the raw PLY vertex properties when trimesh did not map them
    (it knows u/v, s/t and texture_u/texture_v, not texture_s/texture_t)."""
    raw = mesh.metadata.get("_ply_raw", {}).get("vertex", {}).get("data")
    if raw is None:
        return None
    names = raw.dtype.names if hasattr(raw, "dtype") and raw.dtype.names else list(raw)
    for a, b in UV_NAMES:
        if a in names and b in names:
            uv = np.stack([np.asarray(raw[a], dtype=np.float64).reshape(-1),
                           np.asarray(raw[b], dtype=np.float64).reshape(-1)], axis=1)
            return uv if len(uv) == n else None
    return None


def load_mesh(scene_file, shape):
    """Load shape.params["file"]. Returns (v (n,3,3), uv (n,3,2), normals (n,3,3) or None),
    degenerate triangles dropped (with a warning giving their count)."""
    import trimesh
    path = shape.params["file"]
    where = f"{shape.path}.file"
    if os.path.getsize(path) == 0:
        raise SceneError(scene_file, where, f"mesh file is empty: {path}")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            # not force="mesh": that rebuilds the mesh and drops the file's normals
            m = trimesh.load(path, process=False)
            if isinstance(m, trimesh.Scene):     # several objects (OBJ groups): one mesh
                geoms = [g for g in m.geometry.values() if isinstance(g, trimesh.Trimesh)]
                m = trimesh.util.concatenate(geoms) if geoms else None
    except Exception as e:     # trimesh raises many types on corrupt input
        raise SceneError(scene_file, where, f"cannot read mesh {path}: {type(e).__name__}: {e}") from None
    if not isinstance(m, trimesh.Trimesh) or len(m.faces) == 0 or len(m.vertices) == 0:
        raise SceneError(scene_file, where, f"mesh {path} has no triangles")
    V = np.asarray(m.vertices, dtype=np.float64)
    F = np.asarray(m.faces, dtype=np.int64)
    if not np.all(np.isfinite(V)):
        raise SceneError(scene_file, where, f"mesh {path} has non-finite vertex coordinates")
    if F.min() < 0 or F.max() >= len(V):
        raise SceneError(scene_file, where, f"mesh {path} has face indices outside its {len(V)} vertices")
    uv = getattr(m.visual, "uv", None)
    UV = np.asarray(uv, dtype=np.float64) if uv is not None and len(uv) == len(V) else _ply_uv(m, len(V))
    N = np.asarray(m.vertex_normals, dtype=np.float64) if _has_file_normals(m) else None
    if UV is not None and not np.all(np.isfinite(UV)):
        raise SceneError(scene_file, where, f"mesh {path} has non-finite texture coordinates")

    M, tr = world_from_object(shape.params["transform"])
    V = V @ M.T + tr
    if N is not None:
        N = N @ np.linalg.inv(M)            # normals transform by the inverse transpose
        ln = np.linalg.norm(N, axis=1, keepdims=True)
        N = np.where(ln > 0, N / np.where(ln > 0, ln, 1), 0.0)

    tv = V[F]                                # (n, 3, 3)
    e1, e2 = tv[:, 1] - tv[:, 0], tv[:, 2] - tv[:, 0]
    l1, l2 = np.linalg.norm(e1, axis=1), np.linalg.norm(e2, axis=1)
    area = np.linalg.norm(np.cross(e1, e2), axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        keep = (l1 > 0) & (l2 > 0) & (area / (l1 * l2) >= tol.MIN_TRIANGLE_AREA_REL)
    dropped = int((~keep).sum())
    if dropped:
        warnings.warn(f"{scene_file}: {shape.path}: dropped {dropped} degenerate triangle(s) of {path}")
    if not keep.any():
        raise SceneError(scene_file, where, f"mesh {path} has only degenerate triangles")
    F = F[keep]
    tuv = UV[F] if UV is not None else np.broadcast_to(
        np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]), (len(F), 3, 2)).copy()
    tn = N[F] if N is not None else None
    return V[F], tuv, tn
