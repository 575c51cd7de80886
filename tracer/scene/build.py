"""SceneDesc -> host tables (numpy) + BVH. No Dr.Jit here.

Every triangle of the scene (single triangles, both halves of each quad, mesh
faces) goes into one triangle table; spheres and cylinders keep analytic
tables. Each shape of the JSON list has one material; material id = shape id.
"""
from dataclasses import dataclass
import math

import numpy as np

from ..accel.bvh import BVH, build_bvh
from ..geometry import CYLINDER, SPHERE, TRIANGLE, TYPE_SHIFT
from ..geometry import cylinder, sphere, triangle
from .desc import SceneDesc
from .texture import load_texture_image

MATERIAL_SCALARS = ("ka", "kd", "ks", "specularexponent", "reflectivity", "refractiveindex")
MATERIAL_COLORS = ("diffusecolor", "specularcolor")
MATERIAL_FLAGS = ("isreflective", "isrefractive")
# materials["texture"]: index into HostScene.textures, -1 for none (not a parameter)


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


def _as_stored(a, double):
    """`a` rounded to the precision the device tables hold (float32 unless
    `double`), kept as float64: bounds and the BVH are then computed from
    the very values the kernel intersects, so a primitive never pokes out
    of its box by a rounding (the builder rounds boxes outward)."""
    return a if double else np.asarray(a, np.float32).astype(np.float64)


def build_host_scene(desc: SceneDesc, double=False, camera_relative=True) -> HostScene:
    """Host tables and BVH of `desc`; double: the device will hold float64;
    camera_relative: positions relative to the camera (else to the world origin)."""
    import time
    tri_v, tri_uv, tri_shape, tri_n = [], [], [], []
    sph_c, sph_r, sph_shape = [], [], []
    cyl_c, cyl_a, cyl_r, cyl_h, cyl_shape = [], [], [], [], []
    for sid, s in enumerate(desc.shapes):
        p = s.params
        if s.type == "sphere":
            sph_c.append(p["center"]); sph_r.append(p["radius"]); sph_shape.append(sid)
        elif s.type == "cylinder":
            cyl_c.append(p["center"]); cyl_a.append(p["axis"]); cyl_r.append(p["radius"])
            cyl_h.append(p["height"]); cyl_shape.append(sid)
        elif s.type == "triangle":
            tri_v.append(np.array([p["v0"], p["v1"], p["v2"]]))
            tri_n.append(np.zeros((1, 3, 3)))
            tri_uv.append(np.array([p["uv0"], p["uv1"], p["uv2"]]))
            tri_shape.append(np.array([sid]))
        elif s.type == "plane":
            # Two triangles sharing the shape id; uv: v0->(0,0) v1->(1,0) v2->(1,1) v3->(0,1).
            v = [p[k] for k in ("v0", "v1", "v2", "v3")]
            tri_v.append(np.array([[v[0], v[1], v[2]], [v[0], v[2], v[3]]]))
            tri_n.append(np.zeros((2, 3, 3)))
            tri_uv.append(np.array([[[0, 0], [1, 0], [1, 1]], [[0, 0], [1, 1], [0, 1]]], dtype=float))
            tri_shape.append(np.array([sid, sid]))
        elif s.type == "trianglemesh":
            from .mesh import load_mesh
            mv, muv, mn = load_mesh(desc.file, s)
            tri_v.append(mv); tri_uv.append(muv); tri_shape.append(np.full(len(mv), sid))
            tri_n.append(mn if mn is not None else np.zeros_like(mv))
    tv = np.concatenate([x.reshape(-1, 3, 3) for x in tri_v]) if tri_v else np.zeros((0, 3, 3))
    tuv = np.concatenate([x.reshape(-1, 3, 2) for x in tri_uv]) if tri_uv else np.zeros((0, 3, 2))
    ts = np.concatenate(tri_shape).astype(np.int64) if tri_shape else np.zeros(0, np.int64)
    tn = np.concatenate([x.reshape(-1, 3, 3) for x in tri_n]) if tri_n else np.zeros((0, 3, 3))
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
    hs = dict(tri_v=tv - origin, tri_uv=tuv, tri_shape=ts, tri_n=tn,
              sph_c=f3(sph_c) - origin, sph_r=f1(sph_r), sph_shape=i1(sph_shape),
              cyl_c=f3(cyl_c) - origin, cyl_a=f3(cyl_a), cyl_r=f1(cyl_r), cyl_h=f1(cyl_h),
              cyl_shape=i1(cyl_shape))
    for k in ("tri_v", "sph_c", "sph_r", "cyl_c", "cyl_a", "cyl_r", "cyl_h"):
        hs[k] = _as_stored(hs[k], double)

    lo, hi, refs = [], [], []
    if len(tv):
        rv = hs["tri_v"]
        l, h = triangle.bounds_np(rv[:, 0], rv[:, 1], rv[:, 2]); lo.append(l); hi.append(h)
        refs.append((TRIANGLE << TYPE_SHIFT) | np.arange(len(tv)))
    if len(hs["sph_r"]):
        l, h = sphere.bounds_np(hs["sph_c"], hs["sph_r"]); lo.append(l); hi.append(h)
        refs.append((SPHERE << TYPE_SHIFT) | np.arange(len(hs["sph_r"])))
    if len(hs["cyl_r"]):
        l, h = cylinder.bounds_np(hs["cyl_c"], hs["cyl_a"], hs["cyl_r"], hs["cyl_h"])
        lo.append(l); hi.append(h)
        refs.append((CYLINDER << TYPE_SHIFT) | np.arange(len(hs["cyl_r"])))
    bvh, prim_refs, secs, tri_leaf_order = None, np.zeros(0, np.uint32), 0.0, False
    if refs:
        t0 = time.perf_counter()
        bvh = build_bvh(np.concatenate(lo), np.concatenate(hi))
        secs = time.perf_counter() - t0
        prim_refs = np.concatenate(refs).astype(np.uint32)[bvh.prim_order]
        if len(refs) == 1 and len(tv):
            # Triangles only: store the triangle table in leaf order, so the
            # traversal reads triangle `slot` directly (prim_refs = identity).
            perm = bvh.prim_order
            for k in ("tri_v", "tri_uv", "tri_shape", "tri_n"):
                hs[k] = hs[k][perm]
            prim_refs = np.arange(len(perm), dtype=np.uint32)
            tri_leaf_order = True
    lp = f3([l.position for l in desc.lights]) - origin
    li = f3([l.intensity for l in desc.lights])
    mats, textures = _materials(desc)
    images = [load_texture_image(desc, p) for p in textures]
    return HostScene(desc=desc, materials=mats, textures=textures, texture_images=images,
                     light_p=lp, light_i=li, origin=origin,
                     bvh=bvh, prim_refs=prim_refs, bvh_seconds=secs,
                     tri_leaf_order=tri_leaf_order, **hs)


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
