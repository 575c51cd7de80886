"""Triangle meshes from PLY/OBJ files (through trimesh), as host arrays.

Vertices are kept as the file has them: trimesh is asked not to merge or
reorder (``process=False``), so UV seams (vertices duplicated with other UVs)
survive. UV property names ``u/v``, ``s/t`` and ``texture_u/texture_v``,
float or double, faces as ``list uchar int`` or ``uint``, extra properties,
and quads/polygons (triangulated) are all handled by trimesh's readers.

The file is read here (a regular file, at most MAX_MESH_BYTES) and handed to
trimesh as bytes, so that nothing else is opened: an OBJ's ``mtllib`` is not
followed (materials come from the scene file). OBJ text that is not UTF-8 is
decoded as Latin-1 (trimesh would need charset_normalizer to guess). After
the transform, vertices must lie within the precision's coordinate limit, and
triangles with an edge shorter than its shortest length count as degenerate.
"""
import io
import math
import os
import warnings

import numpy as np

from ..errors import SceneError
from .parse import triangle_is_degenerate_np
from .. import tolerances as tol
from .files import read_bounded, shorten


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


def _read(path, fail):
    """The file's bytes and its trimesh file type (from the extension)."""
    data, why = read_bounded(path, tol.MAX_MESH_BYTES, "mesh")
    if data is None:
        fail(why)
    if not data:
        fail("the file is empty")
    ext = os.path.splitext(path)[1].lower().lstrip(".")
    if ext == "obj":
        try:
            data.decode("utf-8")
        except UnicodeDecodeError:
            # Latin-1 maps every byte to a character: comments and names in
            # another 8-bit encoding only change how those read.
            data = data.decode("latin-1").encode("utf-8")
    return data, ext


def load_mesh(scene_file, shape, double=None):
    """Load shape.params["file"]. Returns (v (n,3,3), uv (n,3,2), normals (n,3,3) or None),
    degenerate triangles dropped (with a warning giving their count).

    double : validate against float64's limits (default: the current variant's)."""
    return place_mesh(scene_file, shape, read_mesh(scene_file, shape, double), double)[:3]


def read_mesh(scene_file, shape, double=None):
    """Read and check shape.params["file"] in object space.
    Returns (V (m, 3) float64, F (k, 3) int64, UV (m, 2) or None, N (m, 3) or None);
    :func:`place_mesh` applies the shape's transform (a sweep over the
    transform re-places the mesh without reading the file again)."""
    import trimesh
    if double is None:
        from ..types import T
        double = T().double
    lim = tol.validation_limits(double)
    path = shape.params["file"]
    where = f"{shape.path}.file"
    shown = shorten(path)

    def fail(reason):
        raise SceneError(scene_file, where, f"cannot read mesh {shown}: {reason}")

    data, ext = _read(path, fail)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            # not force="mesh": that rebuilds the mesh and drops the file's normals
            kw = {"skip_materials": True} if ext == "obj" else {}
            m = trimesh.load(io.BytesIO(data), file_type=ext, process=False, **kw)
            if isinstance(m, trimesh.Scene):     # several objects (OBJ groups): one mesh
                geoms = [g for g in m.geometry.values() if isinstance(g, trimesh.Trimesh)]
                m = trimesh.util.concatenate(geoms) if geoms else None
    except Exception as e:     # trimesh raises many types on corrupt input
        fail(f"{type(e).__name__}: {shorten(e)}")
    if not isinstance(m, trimesh.Trimesh) or len(m.faces) == 0 or len(m.vertices) == 0:
        raise SceneError(scene_file, where, f"mesh {shown} has no triangles")
    try:
        V = np.asarray(m.vertices, dtype=np.float64)
        F = np.asarray(m.faces, dtype=np.int64)
    except (TypeError, ValueError, OverflowError) as e:
        fail(f"{type(e).__name__}: {shorten(e)}")
    if V.ndim != 2 or V.shape[1] != 3:
        raise SceneError(scene_file, where, f"mesh {shown} has vertices of shape {V.shape}, expected (n, 3)")
    if F.ndim != 2 or F.shape[1] != 3:
        raise SceneError(scene_file, where, f"mesh {shown} has faces of shape {F.shape}, expected (n, 3)")
    path = shown
    if not np.all(np.isfinite(V)):
        raise SceneError(scene_file, where, f"mesh {path} has non-finite vertex coordinates")
    if F.min() < 0 or F.max() >= len(V):
        raise SceneError(scene_file, where, f"mesh {path} has face indices outside its {len(V)} vertices")
    uv = getattr(m.visual, "uv", None)
    try:
        UV = np.asarray(uv, dtype=np.float64) if uv is not None and len(uv) == len(V) else _ply_uv(m, len(V))
        N = np.asarray(m.vertex_normals, dtype=np.float64) if _has_file_normals(m) else None
    except (TypeError, ValueError, IndexError, KeyError) as e:
        fail(f"{type(e).__name__}: {shorten(e)}")
    if UV is not None and (UV.ndim != 2 or UV.shape != (len(V), 2)):
        UV = None                            # not one (u, v) per vertex: use the default
    if N is not None and N.shape != V.shape:
        N = None                             # not one normal per vertex: use the geometric one
    if UV is not None and not np.all(np.isfinite(UV)):
        raise SceneError(scene_file, where, f"mesh {path} has non-finite texture coordinates")
    if UV is not None and np.abs(UV).max() > lim.max_coord:
        raise SceneError(scene_file, where, f"mesh {path} has texture coordinates beyond "
                                            f"{lim.max_coord:g} ({lim.name} limit)")
    if N is not None and not np.all(np.isfinite(N)):
        N = None
    return MeshData(V, F, UV, N)


class MeshData(tuple):
    """(V, F, UV, N) of a mesh in object space, plus the last placement's
    linear part (`placed`: the 3x3 matrix and everything that depends only
    on it), so a sweep that only translates a mesh re-places it with one
    add and one gather: the normals, the degenerate check and the kept faces
    are those of the same matrix."""

    def __new__(cls, V, F, UV, N):
        self = super().__new__(cls, (V, F, UV, N))
        self.placed = None
        return self


def place_mesh(scene_file, shape, obj, double=None, warn=True):
    """Object-space mesh `obj` (from :func:`read_mesh`) under the shape's
    transform: (v (n,3,3), uv (n,3,2), normals (n,3,3) or None) in world
    space, degenerate triangles dropped (with a warning giving their count
    when `warn`), and the indices of the faces kept. Raises SceneError naming the shape if the transform puts a
    vertex beyond the coordinate limit."""
    if double is None:
        from ..types import T
        double = T().double
    lim = tol.validation_limits(double)
    V, F, UV, N = obj
    path = shorten(shape.params["file"])
    where = f"{shape.path}.file"
    M, tr = world_from_object(shape.params["transform"])
    cached = getattr(obj, "placed", None)
    if cached is not None and np.array_equal(cached[0], M):
        _, VM, tuv, tn, kept, Fk = cached        # only the translation changed
        with np.errstate(over="ignore", invalid="ignore"):
            V = VM + tr
        _check_extent(scene_file, where, path, V, lim, double)
        return V[Fk], tuv, tn, kept
    with np.errstate(over="ignore", invalid="ignore"):
        VM = V @ M.T
        V = VM + tr
    _check_extent(scene_file, where, path, V, lim, double)
    if N is not None:
        with np.errstate(over="ignore", invalid="ignore", divide="ignore", under="ignore"):
            N = N @ np.linalg.inv(M)        # normals transform by the inverse transpose
            # normalise scaled by the largest component, so that neither the
            # squares overflow nor tiny normals underflow to 0
            mx = np.abs(N).max(axis=1, keepdims=True)
            Ns = N / np.where(mx > 0, mx, 1)
            ln = np.linalg.norm(Ns, axis=1, keepdims=True)
            N = np.where((ln > 0) & np.isfinite(ln), Ns / np.where(ln > 0, ln, 1), 0.0)

    tv = V[F]                                # (n, 3, 3)
    e1, e2 = tv[:, 1] - tv[:, 0], tv[:, 2] - tv[:, 0]
    l1, l2 = np.linalg.norm(e1, axis=1), np.linalg.norm(e2, axis=1)
    l3 = np.linalg.norm(tv[:, 2] - tv[:, 1], axis=1)
    area = np.linalg.norm(np.cross(e1, e2), axis=1)
    with np.errstate(invalid="ignore", divide="ignore", under="ignore"):
        keep = ~triangle_is_degenerate_np(l1, l2, l3, area, lim.min_length)
    dropped = int((~keep).sum())
    if dropped and warn:
        warnings.warn(f"{scene_file}: {shape.path}: dropped {dropped} degenerate triangle(s) of {path}")
    if not keep.any():
        raise SceneError(scene_file, where, f"mesh {path} has only degenerate triangles")
    kept = np.flatnonzero(keep)
    F = F[keep]
    tuv = UV[F] if UV is not None else np.broadcast_to(
        np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]), (len(F), 3, 2)).copy()
    tn = N[F] if N is not None else None
    if isinstance(obj, MeshData):
        obj.placed = (M, VM, tuv, tn, kept, F)
    return V[F], tuv, tn, kept


def _check_extent(scene_file, where, path, V, lim, double):
    big = np.abs(V).max() if np.all(np.isfinite(V)) else np.inf
    if big > lim.max_coord:
        hint = "" if double else "; use tracer.set_variant('llvm', double=True) for larger scenes"
        raise SceneError(scene_file, where,
                         f"mesh {path} after its transform has a vertex coordinate of {big:.3g}; "
                         f"expected |x| <= {lim.max_coord:g} ({lim.name} coordinates){hint}")
