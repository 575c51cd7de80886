"""SceneDesc -> host tables (numpy) + BVH. No Dr.Jit here.

Every triangle of the scene (single triangles, both halves of each quad, mesh
faces) goes into one triangle table; spheres and cylinders keep analytic
tables. Each shape of the JSON list has one material; material id = shape id.
"""
from dataclasses import dataclass, field
import math

import numpy as np

from ..accel.bvh import BVH, build_bvh
from ..geometry import CYLINDER, INDEX_MASK, SPHERE, TRIANGLE, TYPE_SHIFT
from ..geometry import cylinder, sphere, triangle
from .desc import SceneDesc
from .texture import load_texture_image

MATERIAL_SCALARS = ("ka", "kd", "ks", "specularexponent", "reflectivity", "refractiveindex")
MATERIAL_COLORS = ("diffusecolor", "specularcolor")
MATERIAL_FLAGS = ("isreflective", "isrefractive")
# materials["texture"]: index into HostScene.textures, -1 for none (set through the
# scene.shapes[i].material.texture parameter, tracer.scene.geoparams.set_texture)


@dataclass
class HostScene:
    desc: SceneDesc
    tri_v: np.ndarray        # (nt, 3, 3) float64 vertices (camera-relative, see `origin`)
    tri_uv: np.ndarray       # (nt, 3, 2) float64
    tri_shape: np.ndarray    # (nt,) int64: shape id
    tri_n: np.ndarray        # (nt, 3, 3) per-vertex shading normals, 0 where the file has none
    sph_c: np.ndarray        # (ns, 3) camera-relative
    sph_r: np.ndarray        # (ns,)
    sph_shape: np.ndarray    # (ns,)
    cyl_c: np.ndarray        # (nc, 3) camera-relative
    cyl_a: np.ndarray        # (nc, 3) unit axis
    cyl_r: np.ndarray        # (nc,)
    cyl_h: np.ndarray        # (nc,) half height
    cyl_shape: np.ndarray    # (nc,)
    materials: dict          # name -> (n_shapes,) or (n_shapes, 3) float64
    textures: list           # texture file paths; materials["texture"] indexes it (-1: none)
    texture_images: list     # (h, w, 3) float32 per texture, values as stored in [0, 1]; bool: 8-bit
    light_p: np.ndarray      # (nl, 3), camera-relative like every position
    light_i: np.ndarray      # (nl, 3)
    origin: np.ndarray       # (3,) float64: world position of the coordinates' origin (camera)
    bvh: BVH                 # None when the scene has no primitive
    prim_refs: np.ndarray    # (n_prims,) uint32, leaf order: type << 30 | index
    bvh_seconds: float = 0.0
    tri_leaf_order: bool = False   # triangles only, stored in BVH leaf order
    tri_local: np.ndarray = None   # (nt,) int64: row index within its shape (planes: 0, 1; meshes: kept face)
    meshes: dict = None            # shape id -> (object-space mesh, faces kept): re-placed by a transform
    texture_sources: dict = field(default_factory=dict)  # texture slot -> the value a parameter set it from

    @property
    def n_prims(self):
        return len(self.prim_refs)


def _materials(desc):
    m = {k: np.array([getattr(s.material, k) for s in desc.shapes], dtype=np.float64).reshape(-1)
         for k in MATERIAL_SCALARS + MATERIAL_FLAGS}
    for k in MATERIAL_COLORS:
        m[k] = np.array([getattr(s.material, k) for s in desc.shapes], dtype=np.float64).reshape(-1, 3)
    textures = sorted({s.material.texture for s in desc.shapes if s.material.texture},
                      key=[s.material.texture for s in desc.shapes].index)
    m["texture"] = np.array([textures.index(s.material.texture) if s.material.texture else -1
                             for s in desc.shapes], dtype=np.float64)
    return m, textures


def as_stored(a, double):
    """`a` rounded to the precision the device tables hold (float32 unless
    `double`), kept as float64: bounds and the BVH are then computed from
    the very values the kernel intersects, so a primitive never pokes out
    of its box by a rounding (the builder rounds boxes outward)."""
    return a if double else np.asarray(a, np.float32).astype(np.float64)


def shape_rows(file, shape, mesh=None, double=False):
    """World-space table rows of one shape: ("tri", v (k,3,3), uv (k,3,2),
    n (k,3,3)), ("sph", c (3,), r) or ("cyl", c, a, r, h); and for meshes
    the object-space mesh and the indices of its faces kept (else None).
    mesh : the shape's object-space mesh (:func:`.mesh.read_mesh`), read
    from its file when None."""
    p = shape.params
    if shape.type == "sphere":
        return ("sph", p["center"], p["radius"]), None
    if shape.type == "cylinder":
        return ("cyl", p["center"], p["axis"], p["radius"], p["height"]), None
    if shape.type == "triangle":
        return ("tri", np.array([[p["v0"], p["v1"], p["v2"]]]), np.array([[p["uv0"], p["uv1"], p["uv2"]]]),
                np.zeros((1, 3, 3))), None
    if shape.type == "plane":
        # Two triangles sharing the shape id; uv: v0->(0,0) v1->(1,0) v2->(1,1) v3->(0,1).
        v = [p[k] for k in ("v0", "v1", "v2", "v3")]
        return ("tri", np.array([[v[0], v[1], v[2]], [v[0], v[2], v[3]]]),
                np.array([[[0, 0], [1, 0], [1, 1]], [[0, 0], [1, 1], [0, 1]]], dtype=float),
                np.zeros((2, 3, 3))), None
    from .mesh import place_mesh, read_mesh
    if mesh is None:
        mesh = read_mesh(file, shape, double)
    mv, muv, mn, kept = place_mesh(file, shape, mesh, double)
    return ("tri", mv, muv, mn if mn is not None else np.zeros_like(mv)), (mesh, kept)


# The shape's vertex name at each (row, slot) of its triangle rows (planes
# are two triangles, see shape_rows); meshes have no per-vertex parameters.
VERTEX_SLOTS = {"triangle": (("v0", "v1", "v2"),), "plane": (("v0", "v1", "v2"), ("v0", "v2", "v3"))}


def build_host_scene(desc: SceneDesc, double=False, camera_relative=True) -> HostScene:
    """Host tables and BVH of `desc`; double: the device will hold float64;
    camera_relative: positions relative to the camera (else to the world origin)."""
    tri_v, tri_uv, tri_shape, tri_n, tri_local = [], [], [], [], []
    sph_c, sph_r, sph_shape = [], [], []
    cyl_c, cyl_a, cyl_r, cyl_h, cyl_shape = [], [], [], [], []
    meshes = {}
    for sid, s in enumerate(desc.shapes):
        rows, mesh = shape_rows(desc.file, s, double=double)
        if mesh is not None:
            meshes[sid] = mesh
        if rows[0] == "sph":
            sph_c.append(rows[1]); sph_r.append(rows[2]); sph_shape.append(sid)
        elif rows[0] == "cyl":
            cyl_c.append(rows[1]); cyl_a.append(rows[2]); cyl_r.append(rows[3])
            cyl_h.append(rows[4]); cyl_shape.append(sid)
        else:
            tri_v.append(rows[1]); tri_uv.append(rows[2]); tri_n.append(rows[3])
            tri_shape.append(np.full(len(rows[1]), sid)); tri_local.append(np.arange(len(rows[1])))
    cat = lambda parts, shape: np.concatenate([x.reshape(shape) for x in parts]) if parts \
        else np.zeros((0,) + shape[1:])
    tv, tuv, tn = cat(tri_v, (-1, 3, 3)), cat(tri_uv, (-1, 3, 2)), cat(tri_n, (-1, 3, 3))
    ts = cat(tri_shape, (-1,)).astype(np.int64)
    tl = cat(tri_local, (-1,)).astype(np.int64)
    f3 = lambda a: np.asarray(a, dtype=np.float64).reshape(-1, 3)
    f1 = lambda a: np.asarray(a, dtype=np.float64).reshape(-1)
    i1 = lambda a: np.asarray(a, dtype=np.int64).reshape(-1)
    # Camera-relative coordinates (DESIGN.md, ROBUST_NOTES 4): every position
    # is stored relative to the camera, subtracted here in float64 before
    # bounds, BVH and the cast to float32, so float32 is densest where the
    # camera looks and a scene 1e5 from the world origin renders like one
    # at it. World positions come back out by adding `origin` (position
    # AOV, parameters, the Mitsuba reference).
    origin = np.asarray(desc.camera.position if camera_relative else (0, 0, 0), dtype=np.float64)
    hs = dict(tri_v=tv - origin, tri_uv=tuv, tri_shape=ts, tri_n=tn, tri_local=tl,
              sph_c=f3(sph_c) - origin, sph_r=f1(sph_r), sph_shape=i1(sph_shape),
              cyl_c=f3(cyl_c) - origin, cyl_a=f3(cyl_a), cyl_r=f1(cyl_r), cyl_h=f1(cyl_h),
              cyl_shape=i1(cyl_shape))
    for k in ("tri_v", "sph_c", "sph_r", "cyl_c", "cyl_a", "cyl_r", "cyl_h"):
        hs[k] = as_stored(hs[k], double)
    lp = f3([l.position for l in desc.lights]) - origin
    li = f3([l.intensity for l in desc.lights])
    mats, textures = _materials(desc)
    images = [load_texture_image(desc, p) for p in textures]
    host = HostScene(desc=desc, materials=mats, textures=textures, texture_images=images,
                     light_p=lp, light_i=li, origin=origin, bvh=None,
                     prim_refs=np.zeros(0, np.uint32), meshes=meshes, **hs)
    build_accel(host)
    return host


def prim_bounds(h):
    """Boxes (lo, hi : (n, 3)) of every primitive: triangle rows, then
    spheres, then cylinders; and the refs (type << 30 | row) in that order."""
    lo, hi, refs = [], [], []
    if len(h.tri_v):
        l, u = triangle.bounds_np(h.tri_v[:, 0], h.tri_v[:, 1], h.tri_v[:, 2]); lo.append(l); hi.append(u)
        refs.append((TRIANGLE << TYPE_SHIFT) | np.arange(len(h.tri_v)))
    if len(h.sph_r):
        l, u = sphere.bounds_np(h.sph_c, h.sph_r); lo.append(l); hi.append(u)
        refs.append((SPHERE << TYPE_SHIFT) | np.arange(len(h.sph_r)))
    if len(h.cyl_r):
        l, u = cylinder.bounds_np(h.cyl_c, h.cyl_a, h.cyl_r, h.cyl_h)
        lo.append(l); hi.append(u)
        refs.append((CYLINDER << TYPE_SHIFT) | np.arange(len(h.cyl_r)))
    if not refs:
        return np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0, np.uint32)
    return np.concatenate(lo), np.concatenate(hi), np.concatenate(refs).astype(np.uint32)


def build_accel(h):
    """Build h.bvh and h.prim_refs from the host tables (in place).

    A scene of triangles only stores its triangle table in BVH leaf order,
    so the traversal reads triangle `slot` directly (prim_refs = identity):
    the triangle rows are permuted here (tri_shape and tri_local say whose
    row each is)."""
    import time
    lo, hi, refs = prim_bounds(h)
    h.bvh, h.prim_refs, h.bvh_seconds, h.tri_leaf_order = None, np.zeros(0, np.uint32), 0.0, False
    if not len(refs):
        return
    t0 = time.perf_counter()
    h.bvh = build_bvh(lo, hi)
    h.bvh_seconds = time.perf_counter() - t0
    h.prim_refs = refs[h.bvh.prim_order]
    if len(h.tri_v) == len(refs):
        perm = h.bvh.prim_order
        for k in ("tri_v", "tri_uv", "tri_shape", "tri_n", "tri_local"):
            setattr(h, k, getattr(h, k)[perm])
        h.prim_refs = np.arange(len(perm), dtype=np.uint32)
        h.tri_leaf_order = True


def refit_accel(h):
    """Refit h.bvh to the host tables' current positions (same nodes and
    leaves, :func:`tracer.accel.bvh.refit`). Returns the seconds it took."""
    import time
    from ..accel.bvh import refit_slots
    t0 = time.perf_counter()
    lo, hi, refs = prim_bounds(h)
    # prim_bounds is in ref order (triangles, spheres, cylinders); the leaf
    # slots hold prim_refs: the bounds of each slot's primitive
    if h.tri_leaf_order:
        pos = None                  # triangles only, stored in slot order
    else:
        pos = _ref_position(h, refs)
    h.bvh = refit_slots(h.bvh, lo if pos is None else lo[pos], hi if pos is None else hi[pos])
    return time.perf_counter() - t0


def _ref_position(h, refs):
    """Index into prim_bounds' order of each leaf slot's primitive."""
    kind = h.prim_refs.astype(np.int64) >> TYPE_SHIFT
    idx = h.prim_refs.astype(np.int64) & INDEX_MASK
    start = {TRIANGLE: 0, SPHERE: len(h.tri_v), CYLINDER: len(h.tri_v) + len(h.sph_r)}
    return np.select([kind == k for k in start], [start[k] + idx for k in start])


def camera_frame(position, look_at, up, fov):
    """Camera basis of SCENE_FORMAT.md: forward f, right = normalize(f x up),
    up' = right x f, and tan(fov/2). Returns numpy (f, right, up', tan_half)."""
    p = np.asarray(position, dtype=np.float64)
    f = np.asarray(look_at, dtype=np.float64) - p
    f /= np.linalg.norm(f)
    r = np.cross(f, np.asarray(up, dtype=np.float64))
    r /= np.linalg.norm(r)
    u = np.cross(r, f)
    return f, r, u, math.tan(math.radians(fov) / 2)
