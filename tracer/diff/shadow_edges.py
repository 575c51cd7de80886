"""Point-light shadow-boundary derivatives by edge sampling, for the
surfaces the camera sees directly (the primary hits).

A point light's hard shadow on a receiver ends where the ray from the light
grazes a silhouette edge of an occluder as seen from the light. Its image
on the screen is a curve Γ across which the pixel integrand jumps, and
Reynolds' theorem adds ``∫_{Γ∩P} (L⁻ − L⁺) v_n dl`` to the interior
derivative, as for the silhouettes of tracer.diff.edges. Per render (single-path
integrator, pinhole camera, light positions or geometry carrying
gradients) this module:

* finds, per light, the occluders' candidate silhouette edges as seen from
  the light (tracer.diff.edges' triangle_edges and sphere circle with the light
  as the eye), and draws N stratified samples e on them: a pilot of
  PILOT_SAMPLES uniform in 3-D edge length, then the final samples from a
  mixture of the pilot's per-piece image length (80%) and the 3-D length
  (20%, so every piece keeps a positive density: unbiased);
* traces (detached) the ray from the light through e beyond it to its
  closest hit r, the receiver (normal n_r), and projects r to the screen;
  the screen tangent of the shadow curve comes from projecting the
  neighbouring edge points e ± h·τ through the receiver's tangent plane,
  which also gives the Jacobian |dx/dl| from 3-D edge length to screen
  length;
* takes the jump L⁻ − L⁺ from two detached camera rays at x ± eps n (the
  Whitted radiance, as tracer.diff.edges): a receiver hidden from the camera,
  an edge point itself in shadow or a light on the receiver's back side
  give L⁺ = L⁻ by themselves;
* rebuilds the screen point differentiably: e(θ) from ``scene.tri_f`` /
  ``scene.sph_f`` (the sphere's silhouette circle depends on the light too),
  the light L(θ) from ``scene.light_p``, ``r = L + t (e − L)`` with t where
  that ray meets the receiver's tangent plane, which follows the
  receiver's own values (a triangle's vertices, a sphere's centre and
  radius: a moving floor moves the shadow on it), and projects it;
  scatter-adds ``(L⁻ − L⁺) · n·(x − detach(x)) · weight`` into x's pixel.

The term is 0 in value; render() adds it with ``dr.replace_grad`` next to
tracer.diff.edges' term, so the primal image is bit for bit unchanged.

Measured (tests/diff/test_shadow_edges.py: a sphere or a triangle over a
diffuse floor, 64x64, 16 spp, the default 32 samples per pixel of shadow
edge, i.e. the 2048-sample floor): d(image sum)/d(light position) within
3.7% (x), 1.8% (y), 2% (z) of central differences of the Whitted image for
the sphere, 3.3% / 0.3% for the triangle, and the sphere's radius
(silhouette + shadow) within 0.2%; the interior derivative alone was 17% to
75% off. Cost: +50 ms (0.14 s against 0.09 s for render + backward at
64x64, 16 spp, 2 shared cores). A moving receiver (test04: a triangle
floor tilted or a sphere floor lifted) within 0.2% / 1%; with its plane
held fixed, as before, 17-83% short.

Cylinders as occluders: their body's two tangent lines as seen from the
light (which move with it) and both cap rims (creases: a silhouette where
only one face sees the light; elsewhere a sample's jump is 0 by itself);
measured within 0.1-4.5% for an upright and a tilted one (test01).

Not covered here: the thin-lens camera (tracer.diff.chain_edges takes it). Shadows seen in mirrors and through
glass are tracer.diff.chain_edges' part.
"""
import math

import drjit as dr
import numpy as np

from ..accel.traverse import PrelimHit, any_hit, closest_hit
from .edges import (FAR_SIDE, PAST_EDGE, View, circle_points, ray_dirs, sphere_circle, concat,
                    edge_points, light_positions, splat, tri_vertices,
                    triangle_edges)
from ..scene.upload import float_array, uint_array
from ..geometry.interaction import surface_interaction
from ..integrators.shading import shade_hit, trace
from ..geometry import CYLINDER, INDEX_MASK, SPHERE, TRIANGLE, TYPE_SHIFT, cylinder, sphere, \
    triangle
from ..types import T
from . import replay, rowwise

PILOT_SAMPLES = 2048        # uniform samples that find where the shadow edges land on the screen
MAX_SAMPLES = 1 << 20
SPHERE_ARCS = 16            # pieces of a sphere's silhouette circle (for the importance)
CYL_SEGMENTS = 8            # pieces of each of a cylinder body's two tangent lines
UNIFORM_MIX = 0.2           # share of the final samples drawn uniform in 3-D edge length
SPHERE_CLEAR = 1e-3         # the ray past a sphere's edge starts this far (x radius) outside it
TANGENT_H = 1e-4            # relative step of the neighbouring edge points
SEEN_TOL = 16               # a camera ray beside r0 sees the receiver where its hit lies
                            # within this many FAR_SIDE of the receiver's plane (PAST_EDGE
                            # before took bumps of the surface in front for it)


class _LightView:
    def __init__(self, o):
        self.o = np.asarray(o, np.float64)


def _pieces(scene):
    """Every candidate edge piece of every light: a list of dicts with
    light, kind ("tri"/"sph") and per-piece arrays, and the 3-D lengths."""
    h = scene.host
    Ls = light_positions(scene)
    out = []
    for li, L in enumerate(Ls):
        lv = _LightView(L)
        if len(h.tri_v):
            # (creases cast no shadow: only silhouettes as seen from the light
            # and boundary edges; issue 21: creases took 95% of the samples)
            rows, sa, sb = triangle_edges(scene, lv, None, creases=False)
            if len(rows):
                # C: the vertex opposite, the occluder's side
                A, B, C = tri_vertices(h, rows, sa, sb, 3 - sa - sb)
                ln = rowwise.norm(B - A)
                k = ln > 0
                out.append(dict(light=li, kind="tri", rows=rows[k], sa=sa[k], sb=sb[k],
                                A=A[k], B=B[k], C=C[k], len=ln[k]))
        for k in range(len(h.sph_r)):
            c, r = np.asarray(h.sph_c[k], np.float64), abs(float(h.sph_r[k]))
            circ = sphere_circle(lv, c, r)
            if circ is None:
                continue
            phi = np.linspace(0.0, 2 * math.pi, SPHERE_ARCS + 1)
            out.append(dict(light=li, kind="sph", sphere=np.full(SPHERE_ARCS, k), center=c,
                            phi0=phi[:-1], dphi=np.diff(phi), circ=circ,
                            len=np.full(SPHERE_ARCS, circ["rho"] * 2 * math.pi / SPHERE_ARCS)))
        for k in range(len(h.cyl_r)):
            out.extend(cylinder.silhouette_pieces(h, k, li, L, CYL_SEGMENTS, SPHERE_ARCS))
    return out, Ls


def _draw(pieces, p, n, rng):
    """n stratified samples over the pieces with probabilities p (flat over
    all pieces; uniform within one). Returns per-sample host records."""
    lens = np.concatenate([pc["len"] for pc in pieces])
    cum = np.cumsum(p)
    u = (np.arange(n) + rng.random(n)) / n * cum[-1]
    j = np.minimum(np.searchsorted(cum, u, side="right"), len(p) - 1)
    frac = np.clip((u - (cum[j] - p[j])) / np.maximum(p[j], 1e-300), 0.0, 1.0)
    w3 = lens[j] / (n * p[j] / cum[-1])          # 3-D length / density
    recs = []
    base = 0
    for pc in pieces:
        m = len(pc["len"])
        sel = (j >= base) & (j < base + m)
        e = j[sel] - base
        f = frac[sel]
        w = w3[sel]
        piece = j[sel]
        if not sel.any():
            # one sample of weight 0: which pieces reach the kernel must not
            # depend on the draw (else a fit compiles whenever one gets none)
            e, f, w, piece = np.zeros(1, np.int64), np.full(1, 0.5), np.zeros(1), np.full(1, base)
        r = dict(kind=pc["kind"], light=np.full(len(e), pc["light"]), w3=w,
                 piece=piece)
        if pc["kind"] in ("cyl", "rim"):
            r.update(cylinder.silhouette_samples(pc, e, f, SPHERE_CLEAR))
        elif pc["kind"] == "tri":
            A, B = pc["A"][e], pc["B"][e]
            r.update(rows=pc["rows"][e], sa=pc["sa"][e], sb=pc["sb"][e], s=f,
                     e=A + f[:, None] * (B - A),
                     tau=(B - A) / pc["len"][e][:, None], inside=pc["C"][e])
        else:
            circ = pc["circ"]
            phi = pc["phi0"][e] + f * pc["dphi"][e]
            tau = -np.sin(phi)[:, None] * circ["e1"] + np.cos(phi)[:, None] * circ["e2"]
            P = circle_points(circ, phi)
            # (the grazing ray is traced from just outside the sphere: a
            # float32 tangent ray past e still "hits" it)
            out = P - pc["center"]
            r.update(sphere=pc["sphere"][e], phi=phi, a=np.repeat(circ["a"][None], len(e), 0),
                     e=P, tau=tau, out=SPHERE_CLEAR * out,
                     inside=np.repeat(pc["center"][None], len(e), 0))
        recs.append(r)
        base += m
    return recs


def _receivers(scene, feats, view, Ls, recs):
    """Trace from the light through each edge point; returns per-record
    (ok, r0, nr, x, nimg, jac, ref) host arrays (ok: hit, in front of the
    camera, inside the image; ref: the receiver's primitive)."""
    E = np.concatenate([r["e"] for r in recs])
    TAU = np.concatenate([r["tau"] for r in recs])
    L = Ls[np.concatenate([r["light"] for r in recs])]
    D = E - L
    dist = rowwise.norm(D)
    D /= dist[:, None]
    # (relative to the distance alone: `max(dist, 1)` before put a scene of
    # size 1e-4 a whole scene size past its edges). Tried: a ray from the
    # light itself, FAR_SIDE beside the edge point away from the occluder;
    # it found faces of the occluder's vertex fans within 1e-6 of the edge,
    # whose boundaries there the camera cannot resolve, and a bunny's
    # self-shadow derivative came out 3x short (0.009 against 0.028).
    O = E + (PAST_EDGE[T().double] * dist)[:, None] * D
    O += np.concatenate([r.get("out", np.zeros_like(r["e"])) for r in recs])
    m, f = len(O), feats.replace(count_rays=False)
    w = replay.bucket(m)
    with dr.suspend_grad():
        valid, P, N, ref = replay.stage(scene, ("shadow receivers", f), _receiver_hits(f),
                                        replay.vec3(O, w), replay.vec3(D, w),
                                        replay.mask(np.ones(m, bool), w))
        ok = np.asarray(valid.numpy(), bool)[:m]
        ref = np.asarray(ref.numpy(), np.uint32)[:m]
        r0 = np.stack([np.asarray(P[k].numpy(), np.float64)[:m] for k in range(3)], 1)
        nr = np.stack([np.asarray(N[k].numpy(), np.float64)[:m] for k in range(3)], 1)

    def onto_plane(e):
        den = np.einsum("ij,ij->i", e - L, nr)
        with np.errstate(divide="ignore", invalid="ignore"):
            tt = np.einsum("ij,ij->i", r0 - L, nr) / den
        return L + tt[:, None] * (e - L)

    h = TANGENT_H * np.maximum(dist, 1.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        r0 = np.where(ok[:, None], onto_plane(E), 0.0)   # on the exact grazing ray
        x = view.project(r0)
        xp = view.project(onto_plane(E + h[:, None] * TAU))
        xm = view.project(onto_plane(E - h[:, None] * TAU))
        dx = (xp - xm) / (2 * h[:, None])
        jac = rowwise.norm(dx)
        tan = dx / jac[:, None]
    ok &= np.all(np.isfinite(r0), 1) & np.all(np.isfinite(x), 1) & np.isfinite(jac) & (jac > 0) & (view.depth(r0) > 0)
    ok &= (x[:, 0] >= 0) & (x[:, 0] < view.W) & (x[:, 1] >= 0) & (x[:, 1] < view.H)
    nimg = np.stack([-tan[:, 1], tan[:, 0]], 1)
    return ok, r0, nr, x, nimg, jac, ref


def _receiver_hits(f):
    """_receivers' device stage: (sc, o, d, active) -> (hit, point, normal,
    primitive) of the rays from the light past the edge points."""
    def body(sc, o, d, active):
        hit, si = trace(sc, f, o, d, active)
        valid = hit.valid
        P = dr.select(valid, si.p, 0.0)
        N = dr.select(valid, si.n, 0.0)
        dr.eval(valid, P, N, hit.prim_ref)
        return valid, P, N, hit.prim_ref
    return body


def _receiver_plane(scene, ref, r0, nr):
    """The receivers' tangent planes (point, normal) at r0 (normals nr), as
    Array3f that follow the receivers' own values: a triangle's plane
    through its gathered vertices, a sphere's tangent plane moved with its
    centre and radius (its normal held: a turn of the plane about the
    tangent point moves the intersection only to second order), a
    cylinder's moved with its centre, radius (the body) and half height
    (a cap), its normal held too."""
    t = T()
    kind = ref >> TYPE_SHIFT
    idx = uint_array(ref & INDEX_MASK)
    R0 = t.Array3f(*[float_array(r0[:, k]) for k in range(3)])
    NR = t.Array3f(*[float_array(nr[:, k]) for k in range(3)])
    is_tri = t.Bool(uint_array((kind == TRIANGLE).astype(np.uint32)) > 0)
    v0, v1, v2 = triangle.gather(scene, idx, is_tri)
    n_tri = dr.normalize(dr.cross(v1 - v0, v2 - v0))
    is_sph = t.Bool(uint_array((kind == SPHERE).astype(np.uint32)) > 0)
    c, r, _ = sphere.gather(scene, idx, is_sph)
    p_sph = c + r * NR
    is_cyl = t.Bool(uint_array((kind == CYLINDER).astype(np.uint32)) > 0)
    cc, ca, cr, ch, _ = cylinder.gather(scene, idx, is_cyl)
    rel = R0 - dr.detach(cc)
    on_cap = dr.abs(dr.dot(NR, dr.detach(ca))) > 0.5        # a cap's normal is +-a
    p_cyl = dr.select(on_cap, cc + dr.select(dr.dot(rel, dr.detach(ca)) > 0, ch, -ch) * ca,
                      cc + cr * NR)
    R0 = dr.select(is_tri, v0, dr.select(is_sph, R0 + (p_sph - dr.detach(p_sph)),
                                         dr.select(is_cyl, R0 + (p_cyl - dr.detach(p_cyl)), R0)))
    NR = dr.select(is_tri, n_tri, NR)
    return R0, NR


def shadow_jump(scene, feats, view, Ls, recs, ok, r0, nr, x, nimg):
    """L(-n side) - L(+n side) across the shadow curve at the receiver
    points r0 (host (m, 3), normals nr) of the samples `recs`, whose screen
    points x have the screen normals nimg: the receiver shaded at r0 itself
    with the sample's light and without it (the same point, the same hit;
    nothing but that light differs across a shadow boundary), signed by the
    side of the occluder. 0 where the camera does not see r0 or another
    occluder hides the edge point from the light. Taking both sides at r0,
    not from camera rays a small screen distance apart, keeps silhouettes
    and creases near the shadow curve out of its jump (issue 21: with the
    light at the camera the shadow term counted the silhouettes again).

    Which side is dark, on the host: the occluder (its triangle's third
    vertex, a sphere's or cylinder's centre: `inside`) lies on one side of
    the plane through the light and the edge's tangent line; the screen
    side whose receiver points lie there is in shadow."""
    t = T()
    dot = lambda a, b: np.einsum("ij,ij->i", a, b)
    E = np.concatenate([r["e"] for r in recs])
    TAU = np.concatenate([r["tau"] for r in recs])
    inside = np.concatenate([r["inside"] for r in recs])
    light = np.concatenate([r["light"] for r in recs])
    out = np.concatenate([r.get("out", np.zeros_like(r["e"])) for r in recs])
    ok = ok & np.concatenate([r.get("silhouette", np.ones(len(r["e"]), bool)) for r in recs])
    L = Ls[light]
    plane = rowwise.cross(E - L, TAU)
    occ = np.sign(dot(plane, inside - L))
    d1 = ray_dirs(view, x + 1e-3 * nimg)      # a camera ray just on the +n side
    with np.errstate(divide="ignore", invalid="ignore"):
        q = view.o + d1 * (dot(r0 - view.o, nr) / dot(d1, nr))[:, None]
    dark_pos = np.sign(dot(plane, q - L)) == occ
    ok &= np.all(np.isfinite(q), 1) & (occ != 0)
    f = feats.replace(count_rays=False)
    # The camera must see the receiver on both sides of the shadow curve, on
    # rays FAR_SIDE (radians) to either side of r0's: a light at the camera
    # puts each shadow boundary exactly behind the occluder's silhouette,
    # where the ray to r0 grazes the occluder and one side is hidden (the
    # silhouette's own jump, which tracer.diff.edges counts).
    m = len(E)
    step = FAR_SIDE[t.double] * view.sy
    D3 = np.concatenate([ray_dirs(view, x), ray_dirs(view, x + step * nimg),
                         ray_dirs(view, x - step * nimg)])
    D3 /= rowwise.norm(D3)[:, None]
    r3, n3 = np.concatenate([r0] * 3), np.concatenate([nr] * 3)
    with np.errstate(divide="ignore", invalid="ignore"):
        t3 = np.einsum("ij,ij->i", r3 - view.o, n3) / np.einsum("ij,ij->i", D3, n3)
    ok &= np.all(np.isfinite(t3.reshape(3, m)), 0) & np.all(t3.reshape(3, m) > 0, 0)
    w = replay.bucket(m)
    group = lambda a: np.concatenate([replay.padded(a[k * m:(k + 1) * m], w) for k in range(3)])
    tt3 = np.where(np.isfinite(t3), t3, 0.0)
    with dr.suspend_grad():
        jump = replay.stage(
            scene, ("shadow jump", f), _jump_body(f),
            replay.mask(np.concatenate([replay.padded(ok, w) & (np.arange(w) < m)] * 3), 3 * w),
            replay.vec3(group(D3), 3 * w), replay.scalar(group(tt3), 3 * w),
            replay.vec3(L, w), replay.vec3(E + out, w), replay.index(light, w),
            replay.mask(dark_pos, w))
        return replay.head(jump, m)


def _jump_body(f):
    """shadow_jump's device stage, (sc, ok3, d3, tt3, L, E, light, dark) ->
    the jump of each of the w samples: the 3w camera rays (the sample's and
    its two beside it, each group w wide) must see the receiver's plane,
    nothing may lie between the light and the edge point, and the receiver
    is shaded with the light and without it."""
    def body(sc, ok3, d3, tt3, Lp, Et, li, dark):
        t = T()
        w = dr.width(Lp)
        o3 = sc.camera.origin + dr.zeros(t.Array3f, 3 * w)
        hit3 = closest_hit(sc, f, o3, d3, active=ok3)
        # each ray's first hit is on the receiver's plane (any primitive: r0
        # may lie on an edge between two of the receiver's triangles)
        seen3 = ok3 & hit3.valid & (dr.abs(hit3.t - tt3) <= SEEN_TOL * FAR_SIDE[t.double] * tt3)
        dr.eval(seen3, hit3.t, hit3.prim_ref, hit3.b1, hit3.b2)
        idx = dr.arange(t.UInt32, w)
        wo = dr.opaque(t.UInt32, w)
        live = dr.gather(t.Bool, seen3, idx) & dr.gather(t.Bool, seen3, idx + wo) & \
            dr.gather(t.Bool, seen3, idx + 2 * wo)
        o = dr.gather(t.Array3f, o3, idx)
        d = dr.gather(t.Array3f, d3, idx)
        hit = PrelimHit(dr.gather(t.Float, hit3.t, idx), dr.gather(t.UInt32, hit3.prim_ref, idx),
                        dr.gather(t.Float, hit3.b1, idx), dr.gather(t.Float, hit3.b2, idx))
        # nothing between the light and the edge point
        de = dr.norm(Et - Lp)
        live &= ~any_hit(sc, f, Lp, (Et - Lp) / de, de * (1.0 - PAST_EDGE[t.double]), live)
        si = surface_interaction(sc, f, o, d, hit)
        on = shade_hit(sc, f, si, d, live, light=li, occluded=dr.zeros(t.Bool, w))
        off = shade_hit(sc, f, si, d, live, light=li, occluded=dr.full(t.Bool, True, w))
        jump = (on.contrib - off.contrib) / sc.n_lights
        jump = dr.select(dark, jump, -jump)
        ok_j = live & dr.isfinite(jump.x) & dr.isfinite(jump.y) & dr.isfinite(jump.z)
        jump = dr.select(ok_j, jump, 0.0)
        dr.eval(jump)
        return jump
    return body


def shadow_edge_term(scene, feats, seed, density, min_weight=None, tile_inverse=None):
    """The shadow-boundary term of the image (Array3f per pixel, tile order
    when `tile_inverse` is given), 0 in value; (None, None) when nothing
    applies. Also returns a stats dict."""
    t = T()
    if feats.lens or not feats.shadows or scene.n_lights == 0 or scene.n_prims == 0:
        return None, None
    pieces, Ls = _pieces(scene)
    if not pieces:
        return None, None
    view = View(scene.camera)
    W, H = view.W, view.H
    lens = np.concatenate([pc["len"] for pc in pieces])
    rng = np.random.default_rng([int(seed) & 0xFFFFFFFF, 0x5AD0])
    # --- pilot: where do the shadow edges land on the screen? ---
    recs = _draw(pieces, lens, PILOT_SAMPLES, rng)
    ok, _, _, _, _, jac, _ = _receivers(scene, feats, view, Ls, recs)
    piece = np.concatenate([r["piece"] for r in recs])
    w3 = np.concatenate([r["w3"] for r in recs])
    contrib = np.zeros(len(lens))
    np.add.at(contrib, piece[ok], (w3 * jac)[ok])
    total = float(contrib.sum())
    if not total > 0:
        return None, None
    n = int(min(MAX_SAMPLES, max(PILOT_SAMPLES, math.ceil(density * total))))
    p = (1 - UNIFORM_MIX) * contrib / total + UNIFORM_MIX * lens / lens.sum()
    recs = _draw(pieces, p, n, rng)
    ok, r0, nr, x, nimg, jac, ref = _receivers(scene, feats, view, Ls, recs)
    w = np.concatenate([r["w3"] for r in recs]) * jac
    # --- the jump: the receiver shaded at r0 with the light and without ---
    # (before the differentiable part: see tracer.diff.edges.primary_edge_term)
    xs = np.where(ok[:, None], x, 0.5)
    jump = shadow_jump(scene, feats, view, Ls, recs, ok, r0, nr, xs, nimg)
    # --- the differentiable screen position of each sample ---
    vns = []
    base = 0
    for r in recs:
        m = len(r["w3"])
        sl = slice(base, base + m)
        base += m
        li = uint_array(r["light"])
        Lp = dr.gather(t.Array3f, scene.light_p, li)
        e = edge_points(scene, r, Lp)
        R0, NR = _receiver_plane(scene, ref[sl], r0[sl], nr[sl])
        tt = dr.dot(R0 - Lp, NR) / dr.dot(e - Lp, NR)
        rp = Lp + tt * (e - Lp)
        px, py = view.project_ad(rp, scene.camera)
        vn = (px - dr.detach(px)) * float_array(nimg[sl, 0]) + (py - dr.detach(py)) * float_array(nimg[sl, 1])
        vn = dr.select(dr.isfinite(vn) & t.Bool(uint_array(ok[sl].astype(np.uint32)) > 0), vn, 0.0)
        vns.append(vn)
    vn = concat(vns)
    out = splat(jump * (vn * float_array(np.where(ok, w, 0.0))), xs, W, H, tile_inverse)
    stats = {"shadow_samples": n, "shadow_length_px": total, "shadow_on_screen": int(ok.sum())}
    return out, stats
