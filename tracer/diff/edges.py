"""Primary-visibility (silhouette) derivatives by edge sampling (Li et al.
2018, "Differentiable Monte Carlo ray tracing through edge sampling").

A pixel is ``I = ∫_P L(y) dy`` (box filter, pixel area 1 in pixel units).
Where a silhouette Γ moves, Reynolds' theorem adds to the interior
derivative (what AD of the samples gives) the boundary term
``∫_{Γ∩P} (L⁻ − L⁺) v_n dl``: n is Γ's screen normal, L± the radiance just
on either side (y ± eps n), v_n the normal velocity of Γ on the screen.

Per render (single-path integrator, pinhole camera, geometry or camera
values carrying gradients) this module:

* finds on the host the candidate edges of the shapes whose values carry
  gradients (every shape's when the camera's do), as seen from the camera:
  triangle edges shared by a front- and a back-facing triangle, boundary
  edges (one triangle: single triangles, planes' outer edges, open meshes),
  creases (normal jumps), and on meshes with vertex normals the shading
  terminators (silhouettes as seen from a light); on a closed mesh the
  camera is outside of, the edges whose triangles all face away are left
  out (they cannot be seen); each sphere's silhouette circle (the tangent
  circle of the view cone, K chords for the sampling measure; every sample
  is moved onto the exact circle and weighted by its Jacobian, so the
  discretisation adds no bias; a circle that the camera's plane cuts, a
  large sphere used as a floor, gets CUT_REFINE times more chords and
  keeps those wholly in front); each cylinder's body tangent lines and cap
  rims (curves sampled the same way);
* clips them to the image, and draws N stratified samples uniform in the
  total screen length (seeded);
* takes the jump at the edge point P itself (face_jump): each side shows
  the edge's own nearest triangle covering it (decided on the host, once
  per edge), shaded a few error bounds inside it with the Whitted radiance
  (the single-path estimator's expectation: no noise in the jump), or,
  where none covers it, the camera ray going on past P; 0 where something
  hides P. Spheres and cylinders take two detached primary rays at
  ``x ± eps n`` (jump_across);
* computes the sample's screen position differentiably, gathering the edge
  endpoints (or the sphere's or cylinder's values) from ``scene.tri_f`` /
  ``scene.sph_f`` / ``scene.cyl_f`` and projecting through the device
  camera (whose values may carry gradients), and scatter-adds
  ``(L⁻ − L⁺) · n·(x − detach(x)) · length / N`` into the pixel holding x.

The term is exactly 0 in value (``x − detach(x)``); render() adds it with
``dr.replace_grad``, so the primal image is bit for bit the one without it.
Measured (tests/diff/test_edges.py, 64x64, 16 spp, 64 edge samples per pixel
of edge length): within 2.2% of central differences of the Whitted image
for a sphere's radius and centre, triangle and plane vertices and a mesh's
translation; at the default 32 the spread over seeds of a mesh's d/dx (a
near-cancellation of its left and right outlines) was 6%, at 4 it was 30%.
Cost: +2 to +22 ms on 30-140 ms renders with backward (64x64 to 256x192).

Not covered here: shadow boundaries (tracer.diff.shadow_edges), edges seen in
mirrors or through glass (tracer.diff.chain_edges), and shading discontinuities (creases of flat-shaded meshes, texture or
material edges).
"""
import math
import warnings
from types import SimpleNamespace

import drjit as dr
import numpy as np

from .. import tolerances as tol
from ..accel.traverse import PrelimHit, any_hit
from ..camera import pinhole_rays
from ..geometry import INVALID_REF, TRIANGLE, cylinder, pack_ref, sphere, triangle
from ..geometry.interaction import surface_interaction
from ..integrators.shading import shade_hit
from ..integrators.whitted import opaque_min_weight, radiance
from ..scene.build import camera_frame
from ..scene.upload import float_array, uint_array
from ..types import T
from . import replay, rowwise

DEFAULT_EDGE_SAMPLES = 32.0  # samples per pixel of silhouette length on the screen (docs/derivatives.md: noise)
MAX_EDGE_SAMPLES = 1 << 21   # at most this many per render (2 rays each)
EPS_PX = 1e-3                # L± are taken this far (pixels) on either side of the edge
SPHERE_CHORDS = 64           # chords of a sphere's silhouette circle (the sampling measure)
CUT_REFINE = 16              # times as many where the camera's plane cuts the circle
CYL_SEGMENTS = 8             # chords of each of a cylinder body's two tangent lines
CYL_ARCS = 64                # chords of each of its cap rims
Z_NEAR = 1e-6                # edges are clipped to this depth in front of the camera
# a triangle's three edges: end points SLOT_A -> SLOT_B, opposite vertex SLOT_C
SLOT_A, SLOT_B, SLOT_C = np.array([0, 1, 2]), np.array([1, 2, 0]), np.array([2, 0, 1])
MAX_MATES = 4                # triangles of one edge whose sides are told apart (non-manifold
                             # edges shared by more keep the first 4)
# The camera ray to a triangle edge point P is tested for occluders up to
# (1 - PAST_EDGE) |P|, and a shadow-edge receiver ray starts PAST_EDGE times
# its distance past the edge point (relative, so both scale with the
# scene): the edge's own triangles contain the point and cross these rays
# only there, and float32 puts them within ~1e-6 of the distance.
PAST_EDGE = {False: 1e-4, True: 1e-9}
# The ray past a silhouette (and the two rays that check a shadow boundary is
# seen on both sides) leave the edge point by this angle (radians) towards
# the far side: exactly through it, the shadow ray from where it lands to a
# light at the camera grazed the edge too and came back dark where the far
# side's limit is lit; any wider, and it stepped over slivers of other faces
# just beyond the edge (which their own edges count: a jump counted twice).
# 4e-6 is ~60 float32 ulps of the distance, far above the error of the points.
FAR_SIDE = {False: 4e-6, True: 1e-12}
INSIDE_ERRORS = 64          # an edge's faces are shaded this many error bounds inside them

_warned = set()


def _warn(msg):
    if msg not in _warned:
        _warned.add(msg)
        warnings.warn(msg, stacklevel=4)


class View:
    """The camera's projection on the host (float64) and on the device."""

    def __init__(self, cam):
        self.W, self.H = cam.width, cam.height
        f, r, u, th = camera_frame(cam.position_h, cam.look_at_h, cam.up_h, cam.fov_h)
        self.o = np.asarray(cam.position_h, np.float64) - cam.origin_w
        self.f, self.r, self.u, self.th = f, r, u, th
        self.sx = self.W / (2.0 * th * self.W / self.H)
        self.sy = self.H / (2.0 * th)

    def depth(self, P):
        return (P - self.o) @ self.f

    def project(self, P):
        """(..., 3) device-frame points -> (..., 2) pixel coordinates (col, row)."""
        q = P - self.o
        z = q @ self.f
        return np.stack([(q @ self.r) / z * self.sx + self.W / 2,
                         self.H / 2 - (q @ self.u) / z * self.sy], axis=-1)

    def project_ad(self, P, cam):
        """The same for an Array3f that may carry gradients, through the
        device camera `cam` (whose values may carry gradients too: a moving
        camera moves every point on the screen)."""
        origin, forward, right, up, tan_half = cam.frame(dr.width(P))
        q = P - origin
        z = dr.dot(q, forward)
        s = cam.height_f / (2.0 * tan_half)    # = self.sx = self.sy (the size opaque)
        return (dr.dot(q, right) / z * s + cam.width_f * 0.5,
                cam.height_f * 0.5 - dr.dot(q, up) / z * s)


def _clip_box(a, b, W, H):
    """Liang-Barsky: (t0, t1) of segments a->b ((n, 2) each) inside [0,W]x[0,H];
    t0 > t1 where a segment misses it."""
    d = b - a
    t0, t1 = np.zeros(len(a)), np.ones(len(a))
    for k, hi in ((0, W), (1, H)):
        for p, q in ((-d[:, k], a[:, k]), (d[:, k], hi - a[:, k])):
            with np.errstate(divide="ignore", invalid="ignore"):
                r = q / p
            par = p == 0
            t0 = np.where(~par & (p < 0), np.maximum(t0, r), t0)
            t1 = np.where(~par & (p > 0), np.minimum(t1, r), t1)
            t1 = np.where(par & (q < 0), -1.0, t1)
    return t0, t1


def light_positions(scene):
    """(n_lights, 3) float64 device-frame positions of the point lights (host):
    the host's copy rounded as the device holds it where no Dr.Jit value set
    them (a read of the device array waits for every kernel launched before
    it, which kept the host from sampling the shadow edges while the primary
    edges' kernels ran: 0.2 s of a 69k-triangle mesh's 0.6 s step)."""
    if getattr(scene, "light_p_on_host", False):
        dtype = np.float64 if T().double else np.float32
        return np.asarray(scene.host.light_p, dtype).astype(np.float64).reshape(-1, 3)
    lp = dr.detach(scene.light_p)
    return np.stack([np.asarray(lp[k].numpy(), np.float64) for k in range(3)], axis=1)


def _hidden_closed(h, rows, V, inv, counts, order, start, swap, shape3, view):
    """Edge groups that no ray from `view` can see: both triangles face away
    from it on a closed, consistently wound mesh that the view point lies
    outside of (issue 21: 56% of a closed mesh's primary edge samples were
    such creases, each traced for nothing). Returns a bool per group."""
    hidden = np.zeros(len(counts), bool)
    first = order[start]
    g_shape = shape3[first]
    paired = counts == 2
    second = order[np.minimum(start + 1, len(order) - 1)]
    good = paired & (shape3[second] == g_shape) & (swap[first] != swap[second])
    tri_shape = np.asarray(h.tri_shape)[rows]
    dot = lambda x, y: np.einsum("ij,ij->i", x, y)
    fn = rowwise.cross(V[:, 1] - V[:, 0], V[:, 2] - V[:, 0])
    front = dot(fn, view.o - V[:, 0]) > 0                         # by the winding
    for sid in np.unique(g_shape):
        mine = g_shape == sid
        if not good[mine].all():
            continue                                              # open or not manifold
        Vs = V[tri_shape == sid]
        a, b, c = (Vs[:, k] - view.o for k in range(3))
        la, lb, lc = (rowwise.norm(x) for x in (a, b, c))
        num = dot(a, rowwise.cross(b, c))
        den = la * lb * lc + dot(a, b) * lc + dot(a, c) * lb + dot(b, c) * la
        winding = np.sum(2 * np.arctan2(num, den)) / (4 * math.pi)
        if abs(winding) > 0.5:
            continue                                              # the view point is inside
        # outward normals have a positive signed volume; flip for inward ones
        outward = np.sum(dot(Vs[:, 0], rowwise.cross(Vs[:, 1], Vs[:, 2]))) > 0
        faces = front if outward else ~front
        vis = faces[first // 3] | faces[second // 3]
        hidden |= mine & ~vis
    return hidden


def _edge_groups(h, rows):
    """What triangle_edges finds of the edges of table rows `rows` that does
    not depend on the view: the half-edges (three a row, end points a, b in
    a canonical order, opposite vertex c) grouped by their end points'
    positions (inv, counts; order and start: each group's members), the
    pairs of two triangles (pair, their members i, j), which of them are
    creases by their normals or shapes (differ). Kept on `h` for the
    positions it was found for (the last two row sets: the silhouettes'
    and the shadows'): a fit w.r.t. the camera or a light keeps the mesh
    where it is."""
    V = np.asarray(h.tri_v[rows], np.float64)                    # (m, 3, 3)
    N = np.asarray(h.tri_n[rows], np.float64)
    kept = getattr(h, "_edge_groups_kept", None)
    if kept is None:
        kept = h._edge_groups_kept = {}
    k = (len(rows), hash(rows.tobytes()))
    if k in kept and all(np.array_equal(x, y) for x, y in zip(kept[k][:3], (rows, V, N))):
        return kept[k][3]
    sa, sb = SLOT_A, SLOT_B
    # Half-edges meet where their end points are the same positions (a
    # mesh's seams repeat vertices): welded by position into vertex ids,
    # each edge is a pair of ids in a canonical order (swap: the half-edge
    # runs against it), and a stable sort of the pairs groups them.
    vid = _vertex_ids(V.reshape(-1, 3)).reshape(-1, 3)
    va, vb = vid[:, sa].reshape(-1), vid[:, sb].reshape(-1)
    swap = va > vb
    key = np.minimum(va, vb) * (int(vid.max()) + 1) + np.maximum(va, vb)
    order = np.argsort(key, kind="stable")
    sk = key[order]
    new = np.ones(len(sk), bool)
    new[1:] = sk[1:] != sk[:-1]
    start = np.flatnonzero(new)
    counts = np.diff(np.append(start, len(sk)))
    inv = np.empty(len(sk), np.int64)
    inv[order] = np.cumsum(new) - 1
    # Creases: the shading jumps across an edge whose two triangles have
    # different normals there (split vertex normals, or flat-shaded
    # triangles at an angle) or belong to different shapes; it moves with
    # the surface like a silhouette, and the same sampling covers it.
    flat = ~np.any(N != 0, axis=(1, 2))
    fn = rowwise.cross(V[:, 1] - V[:, 0], V[:, 2] - V[:, 0])
    nrm_unit = fn / np.maximum(rowwise.norm(fn), 1e-300)[:, None]
    na = np.where(swap[:, None], N[:, sb].reshape(-1, 3), N[:, sa].reshape(-1, 3))
    nb = np.where(swap[:, None], N[:, sa].reshape(-1, 3), N[:, sb].reshape(-1, 3))
    flat3 = np.repeat(flat, 3)
    face3 = np.repeat(nrm_unit, 3, axis=0)
    shape3 = np.repeat(np.asarray(h.tri_shape)[rows], 3)
    pair = np.flatnonzero(counts == 2)
    i, j = order[start[pair]], order[start[pair] + 1]
    differ = (flat3[i] != flat3[j]) | (shape3[i] != shape3[j])
    both_flat = flat3[i] & flat3[j]
    differ |= both_flat & (np.abs(np.einsum("ij,ij->i", face3[i], face3[j])) < 1 - 1e-9)
    differ |= ~both_flat & (np.any(na[i] != na[j], axis=1) | np.any(nb[i] != nb[j], axis=1))
    g = SimpleNamespace(V=V, swap=swap, inv=inv, counts=counts, order=order,
                        start=start, pair=pair, i=i, j=j, differ=differ, both_flat=both_flat,
                        shape3=shape3)
    if len(kept) >= 2:              # (the primary and the shadow edges' row sets)
        kept.clear()
    kept[k] = (rows, V, N, g)
    return g


def _half_edges(V, swap):
    """The end points a, b (in the canonical order: swapped where `swap`)
    and the opposite vertex c of the three half-edges of each triangle of V
    ((m, 3, 3)), (3m, 3) each."""
    a = V[:, SLOT_A].reshape(-1, 3)
    b = V[:, SLOT_B].reshape(-1, 3)
    c = V[:, SLOT_C].reshape(-1, 3)
    return np.where(swap[:, None], b, a), np.where(swap[:, None], a, b), c


_HASH = np.array([0x9E3779B97F4A7C15, 0xC2B2AE3D27D4EB4F, 0x165667B19E3779F9], np.uint64)


def _vertex_ids(P):
    """An id per row of P ((k, 3) float64), the same for rows equal bit for
    bit and different otherwise: the unique values of a hash of the rows'
    bits (a sort of k 64-bit integers: sorting the rows' bytes took 4x as
    long), checked against the rows themselves, whose byte sort decides
    where two hashes collide."""
    u = np.ascontiguousarray(P).view(np.uint64)
    hsh = (u[:, 0] * _HASH[0]) ^ (u[:, 1] * _HASH[1]) ^ (u[:, 2] * _HASH[2])
    _, first, ids = np.unique(hsh, return_index=True, return_inverse=True)
    ids = ids.reshape(-1)
    if not np.array_equal(u, u[first[ids]]):
        key = np.ascontiguousarray(P).view(np.dtype((np.void, 24))).ravel()
        ids = np.unique(key, return_inverse=True)[1].reshape(-1)
    return ids


def triangle_edges(scene, view, shapes, creases=True, mates=False, lights=(), cull=False):
    """Silhouette and boundary edges of the triangles of `shapes` (None: all),
    and with `creases` the edges across which the shading jumps: normal
    jumps, and where triangles with vertex normals meet at a silhouette as
    seen from one of `lights` ((k, 3) positions), the shadow terminator (the
    shading normal lights both sides, the shadow ray only one).
    Returns (rows, slot_a, slot_b) int arrays: edge from vertex slot_a to
    slot_b of table row `rows`; with `mates` also (mate_rows, mate_opp),
    (k, MAX_MATES) int arrays: the table rows of every triangle that has
    the edge and the slot of its vertex opposite the edge (-1 padded).
    cull: leave out the edges that `view` cannot see on closed meshes."""
    h = scene.host
    rows = np.arange(len(h.tri_v)) if shapes is None else \
        np.flatnonzero(np.isin(h.tri_shape, list(shapes)))
    if len(rows) == 0:
        return (np.zeros(0, np.int64),) * (3 + 2 * mates)
    g = _edge_groups(h, rows)
    a, b, c = _half_edges(g.V, g.swap)
    i, j, pair = g.i, g.j, g.pair
    # Which side of the plane through the camera and the edge each triangle
    # lies on (independent of the winding): an edge is a silhouette where
    # both triangles lie on the same side, i.e. one faces the camera and
    # the other away.
    f = np.sign(np.einsum("ij,ij->i", rowwise.cross(a - view.o, b - view.o), c - view.o))
    counts = g.counts
    fmin = np.full(len(counts), np.inf)
    fmax = np.full(len(counts), -np.inf)
    np.minimum.at(fmin, g.inv, f)
    np.maximum.at(fmax, g.inv, f)
    keep_group = (counts == 1) | ((counts == 2) & (fmin == fmax)) | (counts > 2)
    differ = g.differ.copy()
    for Lp in (lights if creases else ()):
        # both triangles on one side of the plane through the light and the
        # edge: a silhouette from the light. With vertex normals (flat pairs
        # at an angle are creases already) the side the light's shadow ray
        # cannot reach is still shaded by its normal, so the image jumps
        # there (issue 21: 44% of a smooth mesh's shadow derivative was this)
        fl = np.sign(np.einsum("ij,ij->i", rowwise.cross(a - Lp, b - Lp), c - Lp))
        differ |= ~g.both_flat & (fl[i] == fl[j]) & (fl[i] != 0)
    if creases:
        keep_group[pair[differ]] = True
    if cull:
        keep_group &= ~_hidden_closed(h, rows, g.V, g.inv, counts, g.order, g.start, g.swap,
                                      g.shape3, view)
    order, start = g.order, g.start
    sa, sb, sc = SLOT_A, SLOT_B, SLOT_C
    # one representative per kept group: its first member
    grp = np.flatnonzero(keep_group)
    firsts = order[start[grp]]
    tri, e = np.divmod(firsts, 3)
    out = (rows[tri], sa[e], sb[e])
    if mates:
        j = np.arange(MAX_MATES)
        has = j[None, :] < counts[grp][:, None]
        member = order[np.minimum(start[grp][:, None] + j[None, :], len(order) - 1)]
        mt, me = np.divmod(member, 3)
        out += (np.where(has, rows[mt], -1), np.where(has, sc[me], -1))
    return out


def _segments_of_edges(view, A, B):
    """Clip 3-D edges A->B ((n, 3)) to the near depth and the image. Returns
    (keep, s0, s1, xa, xb, t0, t1): the 3-D parameter range kept, its
    screen end points and the screen parameter range inside the image."""
    za, zb = view.depth(A), view.depth(B)
    keep = (za > Z_NEAR) | (zb > Z_NEAR)
    with np.errstate(divide="ignore", invalid="ignore"):
        sc = (Z_NEAR - za) / (zb - za)
    s0 = np.where(za > Z_NEAR, 0.0, sc)
    s1 = np.where(zb > Z_NEAR, 1.0, sc)
    s0, s1 = np.where(keep, s0, 0.0), np.where(keep, s1, 1.0)
    A2 = A + s0[:, None] * (B - A)
    B2 = A + s1[:, None] * (B - A)
    xa, xb = view.project(A2), view.project(B2)
    xa, xb = np.where(keep[:, None], xa, 0.0), np.where(keep[:, None], xb, 0.0)
    t0, t1 = _clip_box(xa, xb, view.W, view.H)
    keep &= t1 > t0
    return keep, s0, s1, xa, xb, t0, t1, view.depth(A2), view.depth(B2)


class _Samples:
    """Host-side samples: screen point x (n, 2), normal n (n, 2), weight (n,)
    (length / N, with any Jacobian), and what the device needs to rebuild x."""


def _stratified(lengths, n, rng):
    """n stratified positions along the concatenation of `lengths`: (edge
    index, position within the edge as a fraction)."""
    cum = np.cumsum(lengths)
    u = (np.arange(n) + rng.random(n)) / n * cum[-1]
    k = np.minimum(np.searchsorted(cum, u, side="right"), len(lengths) - 1)
    start = cum[k] - lengths[k]
    frac = np.clip((u - start) / np.maximum(lengths[k], 1e-300), 0.0, 1.0)
    return k, frac


def sample_edges(scene, feats, density=DEFAULT_EDGE_SAMPLES, seed=0, shapes=None):
    """The host part: candidate edges -> samples. Returns a dict of numpy
    arrays, or None when no edge is on the screen."""
    h = scene.host
    view = View(scene.camera)
    W, H = view.W, view.H
    pieces = []     # (kind, records..., length)
    # --- triangle edges ---
    camera = scene.camera.grad_enabled()      # every edge moves with the camera
    if camera:
        shapes = None
    tri_on = dr.grad_enabled(scene.tri_f) or camera
    if tri_on and len(h.tri_v):
        lights = light_positions(scene) if feats.shading_normals and feats.shadows else ()
        rows, sa, sb, mrows, mopp = triangle_edges(scene, view, shapes, mates=True, lights=lights,
                                                   cull=True)
        if len(rows):
            A, B = tri_vertices(h, rows, sa, sb)
            keep, s0, s1, xa, xb, t0, t1, za, zb = _segments_of_edges(view, A, B)
            L = rowwise.norm(xb - xa) * (t1 - t0)
            keep &= L > 0
            if keep.any():
                k = np.flatnonzero(keep)
                rec = dict(rows=rows[k], sa=sa[k], sb=sb[k], s0=s0[k], s1=s1[k], xa=xa[k],
                           xb=xb[k], t0=t0[k], t1=t1[k], za=za[k], zb=zb[k], mrows=mrows[k],
                           mopp=mopp[k])
                rec["pos"], rec["neg"] = face_sides(scene, view, rec)
                pieces.append(("tri", rec, L[k]))
    # --- sphere silhouette circles ---
    if (dr.grad_enabled(scene.sph_f) or camera) and len(h.sph_r):
        ks = np.arange(len(h.sph_r)) if shapes is None else \
            np.flatnonzero(np.isin(h.sph_shape, list(shapes)))
        for k in ks:
            circ = sphere_circle(view, np.asarray(h.sph_c[k], np.float64), abs(float(h.sph_r[k])))
            if circ is None:
                continue
            front = view.depth(circ["points"]) > Z_NEAR
            if not front.all():
                # the camera's plane cuts the circle (a large sphere, a floor):
                # finer chords, and only those wholly in front (the cut ones
                # project far outside the image)
                circ["phi"] = np.linspace(0.0, 2 * math.pi, SPHERE_CHORDS * CUT_REFINE + 1)
                circ["points"] = circle_points(circ, circ["phi"])
                front = view.depth(circ["points"]) > Z_NEAR
            P, phi = circ["points"], circ["phi"]
            with np.errstate(divide="ignore", invalid="ignore"):
                x = np.where(front[:, None], view.project(P), 0.0)
            xa, xb = x[:-1], x[1:]
            t0, t1 = _clip_box(xa, xb, W, H)
            chord = rowwise.norm(xb - xa)
            L = chord * np.maximum(t1 - t0, 0.0)
            keep = (L > 0) & front[:-1] & front[1:]
            if keep.any():
                j = np.flatnonzero(keep)
                pieces.append(("sph", dict(
                    p0=phi[j], dp=phi[j + 1] - phi[j], t0=t0[j], t1=t1[j], chord=chord[j],
                    point=lambda e, q, circ=circ: circle_points(circ, q),
                    fields=lambda e, q, k=k, circ=circ: dict(
                        sphere=np.full(len(e), k), phi=q, a=np.repeat(circ["a"][None], len(e), 0))),
                    L[j]))
    # --- cylinder outlines (the body's tangent lines and the cap rims) ---
    if (camera or dr.grad_enabled(scene.cyl_f)) and len(h.cyl_r):
        for k in range(len(h.cyl_r)):
            if shapes is not None and int(h.cyl_shape[k]) not in shapes:
                continue
            for pc in cylinder.silhouette_pieces(h, k, 0, view.o, CYL_SEGMENTS, CYL_ARCS):
                rec = _cylinder_piece(view, pc)
                if rec is not None:
                    pieces.append((pc["kind"], rec, rec.pop("L")))
    if not pieces:
        return None
    lengths = np.concatenate([p[2] for p in pieces])
    total = float(lengths.sum())
    n = int(min(MAX_EDGE_SAMPLES, max(1, math.ceil(density * total))))
    rng = np.random.default_rng([int(seed) & 0xFFFFFFFF, 0x5EED])
    which, frac = _stratified(lengths, n, rng)
    out = {"tri": None, "sph": None, "cyl": None, "rim": None, "total_length": total, "n": n}
    base = 0
    for kind, rec, L in pieces:
        sel = (which >= base) & (which < base + len(L))
        e = which[sel] - base
        f = frac[sel]
        base += len(L)
        # A piece without samples still gives one sample of weight 0: which
        # kinds reach the kernel must not depend on the draw, or a fit
        # compiles a new kernel whenever a kind happens to get none.
        empty = not sel.any()
        if empty:
            e, f = np.zeros(1, np.int64), np.full(1, 0.5)
        t = rec["t0"][e] + f * (rec["t1"][e] - rec["t0"][e])      # screen parameter
        w = np.full(len(e), 0.0 if empty else total / n)
        if kind == "tri":
            xa, xb = rec["xa"][e], rec["xb"][e]
            x = xa + t[:, None] * (xb - xa)
            za, zb = rec["za"][e], rec["zb"][e]
            sp = t * za / ((1 - t) * zb + t * za)                   # perspective-correct
            s = rec["s0"][e] + sp * (rec["s1"][e] - rec["s0"][e])
            tan = xb - xa
            out["tri"] = dict(rows=rec["rows"][e], sa=rec["sa"][e], sb=rec["sb"][e], s=s,
                              x=x, tangent=tan, w=w, pos=[a[e] for a in rec["pos"]],
                              neg=[a[e] for a in rec["neg"]])
        else:
            # a curve (a sphere's outline, a cylinder's tangent line or rim):
            # the chord's screen parameter maps to the curve's parameter, the
            # sample sits on the exact curve, weighted by arc / chord
            param = rec["p0"][e] + t * rec["dp"][e]
            point = lambda q: rec["point"](e, q)
            x = view.project(point(param))
            dl = 1e-6 * np.maximum(np.abs(rec["dp"][e]), 1e-300)
            dx = (view.project(point(param + dl)) - view.project(point(param - dl))) / \
                (2 * dl)[:, None]
            speed = rowwise.norm(dx)
            w = w * speed * np.abs(rec["dp"][e]) / rec["chord"][e]  # arc / chord Jacobian
            inside = (x[:, 0] >= 0) & (x[:, 0] < W) & (x[:, 1] >= 0) & (x[:, 1] < H)
            d = dict(rec["fields"](e, param), x=x, tangent=dx, w=w)
            if not inside.any():                 # keep one sample, weight 0 (see above)
                inside = np.arange(len(e)) == 0
                d["w"] = np.zeros(len(e))
                d["x"] = np.clip(x, 0.0, [W - 1e-3, H - 1e-3])
            d = {kk: (v[inside] if isinstance(v, np.ndarray) else v) for kk, v in d.items()}
            prev = out[kind]
            out[kind] = d if prev is None else {
                kk: (np.concatenate([prev[kk], d[kk]]) if isinstance(d[kk], np.ndarray) else d[kk])
                for kk in d}
    return out


def _cylinder_piece(view, pc):
    """Screen chords of one cylinder silhouette piece list `pc` (from
    tracer.geometry.cylinder.silhouette_pieces, as seen from the camera):
    the record sample_edges draws from, or None when none is on the screen."""
    g = pc["geo"]
    body = pc["kind"] == "cyl"
    if body:
        p0, dp = pc["z0"], pc["dz"]
        def point(e, q):
            n = len(q)
            return cylinder.body_line(np.repeat(g["c"][None], n, 0), np.repeat(g["a"][None], n, 0),
                                      g["r"], np.repeat(g["L"][None], n, 0), pc["sign"][e], q)
        fields = lambda e, q: dict(cyl=pc["cyl"][e], kind="cyl", sign=pc["sign"][e], z=q)
    else:
        p0, dp = pc["phi0"], pc["dphi"]
        point = lambda e, q: cylinder.rim_points(pc, e, q)[0]
        fields = lambda e, q: dict(cyl=pc["cyl"][e], kind="rim", e=point(e, q), phi=q,
                                   cap=pc["cap"][e], u0=np.repeat(pc["u"][None], len(e), 0))
    all_e = np.arange(len(p0))
    A, B = point(all_e, p0), point(all_e, p0 + dp)
    front = (view.depth(A) > Z_NEAR) & (view.depth(B) > Z_NEAR)
    with np.errstate(divide="ignore", invalid="ignore"):
        xa = np.where(front[:, None], view.project(A), 0.0)
        xb = np.where(front[:, None], view.project(B), 0.0)
    t0, t1 = _clip_box(xa, xb, view.W, view.H)
    chord = rowwise.norm(xb - xa)
    L = chord * np.maximum(t1 - t0, 0.0)
    keep = front & (L > 0)
    if not keep.any():
        return None
    j = np.flatnonzero(keep)
    sub = lambda e: j[e]                  # sample indices are into the kept pieces
    return dict(p0=p0[j], dp=dp[j], t0=t0[j], t1=t1[j], chord=chord[j], L=L[j],
                point=lambda e, q: point(sub(e), q), fields=lambda e, q: fields(sub(e), q))


def sphere_circle(view, c, r):
    """The silhouette circle of sphere (c, r) from the camera, None if the
    camera is inside it."""
    q = c - view.o
    d = float(np.linalg.norm(q))
    if d <= r * (1 + 1e-9):
        return None
    w = q / d
    a = np.zeros(3)
    a[int(np.argmin(np.abs(w)))] = 1.0
    e1 = a - (a @ w) * w
    e1 /= np.linalg.norm(e1)
    e2 = rowwise.cross(w, e1)
    circ = dict(cs=c - (r * r / d) * w, rho=r * math.sqrt(1 - (r / d) ** 2), e1=e1, e2=e2, a=a)
    circ["phi"] = np.linspace(0.0, 2 * math.pi, SPHERE_CHORDS + 1)
    circ["points"] = circle_points(circ, circ["phi"])
    return circ


def circle_points(circ, phi):
    return circ["cs"] + circ["rho"] * (np.cos(phi)[:, None] * circ["e1"] +
                                       np.sin(phi)[:, None] * circ["e2"])


def edge_points(scene, rec, eye):
    """The device-frame points of edge samples `rec` (a "tri" record: table
    rows, vertex slots sa/sb and the parameter s along the edge; a sphere
    record: sphere index, reference axis a and angle phi on its silhouette
    circle as seen from `eye`, an Array3f; a cylinder record of
    tracer.geometry.cylinder.silhouette_samples), gathered from scene.tri_f /
    scene.sph_f / scene.cyl_f so that they carry the tables' gradients."""
    t = T()
    if "cyl" in rec:          # a body's tangent line follows the eye too
        c, a, r, hh, _ = cylinder.gather(scene, uint_array(rec["cyl"]))
        if rec["kind"] == "rim":
            # c + cap h a + r (cos phi u + sin phi v), the host's frame u kept
            # perpendicular to a moving axis
            u0 = t.Array3f(*[float_array(rec["u0"][:, k]) for k in range(3)])
            u = dr.normalize(u0 - dr.dot(u0, a) * a)
            v = dr.cross(a, u)
            phi = float_array(rec["phi"])
            return c + float_array(rec["cap"]) * hh * a + r * (dr.cos(phi) * u + dr.sin(phi) * v)
        return cylinder.body_line(c, a, r, eye, float_array(rec["sign"]), float_array(rec["z"]), xp=dr)
    if "rows" in rec:
        g = lambda base: t.Array3f(*[dr.gather(t.Float, scene.tri_f, uint_array(base + c))
                                     for c in range(3)])
        A = g(rec["rows"].astype(np.int64) * triangle.STRIDE + 3 * rec["sa"])
        B = g(rec["rows"].astype(np.int64) * triangle.STRIDE + 3 * rec["sb"])
        return A + float_array(rec["s"]) * (B - A)
    k = rec["sphere"].astype(np.int64) * sphere.WORDS
    c = t.Array3f(*[dr.gather(t.Float, scene.sph_f, uint_array(k + i)) for i in range(3)])
    r = dr.abs(dr.gather(t.Float, scene.sph_f, uint_array(k + 3)))
    q = c - eye
    d = dr.norm(q)
    w = q / d
    a = t.Array3f(float_array(rec["a"][:, 0]), float_array(rec["a"][:, 1]), float_array(rec["a"][:, 2]))
    e1 = dr.normalize(a - dr.dot(a, w) * w)
    e2 = dr.cross(w, e1)
    phi = float_array(rec["phi"])
    return c - (r * r / d) * w + r * dr.sqrt(1 - dr.square(r / d)) * \
        (dr.cos(phi) * e1 + dr.sin(phi) * e2)


def jump_across(scene, feats, x, nrm, min_weight):
    """Radiance on the far side minus the near side of an image-space curve,
    L(x - EPS_PX n) - L(x + EPS_PX n), for pixel positions x (m, 2) with
    normals nrm (m, 2): two detached camera rays per sample. Non-finite
    jumps are 0."""
    m = len(x)
    w = replay.bucket(m)
    # the -n sides then the +n sides, each group padded to w (replay.bucket)
    xs = np.concatenate([replay.padded(x + EPS_PX * nrm, w), replay.padded(x - EPS_PX * nrm, w)])
    f = feats.replace(count_rays=False)
    mw = opaque_min_weight(min_weight)
    with dr.suspend_grad():
        jump = replay.stage(scene, ("jump across", f), _jump_across_body(f),
                            replay.scalar(xs[:, 0], 2 * w), replay.scalar(xs[:, 1], 2 * w), mw)
        return replay.head(jump, m)


def _jump_across_body(f):
    """jump_across's device stage: (sc, x, y, min_weight) -> the far side's
    radiance minus the near side's for the w samples whose 2w lanes are the
    camera rays through (x, y): the far sides, then the near sides."""
    def body(sc, X, Y, mw):
        t = T()
        w = dr.width(X) // 2
        zero = dr.zeros(t.UInt32, 2 * w)
        o, d = pinhole_rays(sc.camera, zero, zero, X, Y)
        Lr = radiance(sc, f, o, d, min_weight=mw)
        dr.eval(Lr)     # once: each gather below would otherwise trace it again per channel
        idx = dr.arange(t.UInt32, w)
        jump = dr.gather(t.Array3f, Lr, idx + dr.opaque(t.UInt32, w)) - dr.gather(t.Array3f, Lr, idx)
        jump = dr.select(dr.isfinite(jump.x) & dr.isfinite(jump.y) & dr.isfinite(jump.z),
                         jump, 0.0)
        dr.eval(jump)
        return jump
    return body


def ray_dirs(view, x):
    """Unnormalised device-frame directions of the camera rays through the
    pixel positions x (n, 2) (the inverse of View.project)."""
    a = (x[:, 0] - view.W / 2) / view.sx
    b = (view.H / 2 - x[:, 1]) / view.sy
    # per column (f + a r + b u, in that order): the (n, 3) temporaries of
    # the broadcast form took 2-3x the time for a bunny's 977k rays
    out = np.empty((len(a), 3))
    for k in range(3):
        out[:, k] = view.f[k] + a * view.r[k] + b * view.u[k]
    return out


def face_sides(scene, view, rec):
    """What each side of each triangle edge of `rec` (the records of
    sample_edges' "tri" pieces: rows, sa, sb, s0, s1, xa, xb, mrows, mopp)
    shows right at its points (host, float64): for the +n and the -n side of
    the edge's screen normal n, the table row of the nearest triangle of the
    edge that covers that side, the slots of the edge's end points A, B and
    of the opposite vertex in that triangle, and row -1 where none does (a
    silhouette's or a boundary's far side: there the ray goes on past the
    edge). All of it is the same along an edge: the plane through the camera
    and the edge, and the order in which the rays beside the edge cross the
    planes of its triangles (they all contain the edge), do not change
    along it. Returns ((row, slot_a, slot_b, slot_opp) of +n, the same of -n)."""
    h = scene.host
    k = len(rec["rows"])
    ar = np.arange(k)
    A, B = tri_vertices(h, rec["rows"], rec["sa"], rec["sb"])
    P = A + (0.5 * (rec["s0"] + rec["s1"]))[:, None] * (B - A)      # a point of the edge
    x = view.project(P)
    tan = rec["xb"] - rec["xa"]
    tan = tan / np.maximum(rowwise.norm(tan), 1e-300)[:, None]
    nrm = np.stack([-tan[:, 1], tan[:, 0]], axis=1)
    plane = rowwise.cross(A - view.o, B - view.o)     # normal of the plane through camera and edge
    dot = lambda a, b: np.einsum("ij,ij->i", a, b)
    screen_side = np.sign(dot(plane, ray_dirs(view, x + nrm)))
    mates = []
    for j in range(rec["mrows"].shape[1]):
        row, opp = rec["mrows"][:, j], rec["mopp"][:, j]
        F = np.asarray(h.tri_v[np.maximum(row, 0)], np.float64)       # (k, 3, 3)
        C = F[ar, np.maximum(opp, 0)]
        slot_a = np.argmax(np.all(F == A[:, None, :], axis=2), axis=1)
        slot_b = np.argmax(np.all(F == B[:, None, :], axis=2), axis=1)
        N = rowwise.cross(F[:, 1] - F[:, 0], F[:, 2] - F[:, 0])
        # the side of the camera-edge plane its third vertex lies on, on the screen
        mates.append((row, opp, slot_a, slot_b, N, np.sign(dot(plane, C - view.o)) * screen_side))
    out = []
    for side in (1.0, -1.0):
        d = ray_dirs(view, x + side * 1e-3 * nrm)
        best_t = np.full(k, np.inf)
        best = [np.full(k, -1)] + [np.zeros(k, np.int64)] * 3
        for row, opp, slot_a, slot_b, N, where in mates:
            with np.errstate(divide="ignore", invalid="ignore"):
                tt = dot(N, P - view.o) / dot(N, d)
            ok = (row >= 0) & (where == side) & np.isfinite(tt) & (tt > 0) & (tt < best_t)
            best_t = np.where(ok, tt, best_t)
            best = [np.where(ok, new, old) for new, old in zip((row, slot_a, slot_b, opp), best)]
        out.append(best)
    return out[0], out[1]


def tri_vertices(h, rows, *slots):
    """The vertices `slots` (0-2, one per row) of the host triangles `rows`:
    an (n, 3) float64 array per slot, np.take of the flattened table
    (gathering each row's whole triangle and indexing it, V[arange, slot],
    took 3-5x the time; the same numbers)."""
    flat = np.asarray(h.tri_v, np.float64).reshape(-1, 3)
    return [np.take(flat, 3 * rows + k, axis=0) for k in slots]


def _barycentrics(h, side, s):
    """(b1, b2) of the points A + s (B - A) of each sample's triangle `side`
    (row, slot_a, slot_b, slot_opp), moved towards the third vertex by
    INSIDE_ERRORS times the hit point's error bound (gamma(7) times the
    vertices' magnitude, tracer.geometry.triangle.interaction), at most
    half way: the face's one-sided limit. At the edge itself, or a fixed
    fraction of the triangle inside it (1e-4 before), the shadow ray's
    spawn offset reached across the edge on small triangles, and a face's
    shadow ray found the neighbour (issue 21: a bunny's self-shadow
    derivative 7% short).

    Per sample only its three vertices are gathered and the weights of
    slots 1 and 2 built from the slot comparisons, in the order of the
    accumulation into a weight per slot (which gathered each sample's
    whole triangle and took 60-100 ms for a bunny's 488,606 samples; the
    same numbers bit for bit, tests/diff/test_edges.py test12)."""
    row, sa, sb, so = np.maximum(side[0], 0), side[1], side[2], side[3]
    tv = np.asarray(h.tri_v, np.float64)
    A, B, C = tri_vertices(h, row, sa, sb, so)
    e = B - A
    height = rowwise.norm(rowwise.cross(e, C - A)) / np.maximum(rowwise.norm(e), 1e-300)
    # the largest vertex magnitude of each sample's triangle, per triangle
    # where there are fewer triangles than samples
    V = tv if len(tv) <= len(s) else np.take(tv, row, axis=0)
    a = np.abs(V)
    mag = rowwise.largest(a[:, :, 0] + a[:, :, 1] + a[:, :, 2])
    bound = tol.gamma(7, T().double) * (mag[row] if V is tv else mag)
    with np.errstate(divide="ignore", invalid="ignore"):
        inward = np.clip(INSIDE_ERRORS * bound / height, 0.0, 0.5)
    inward = np.where(np.isfinite(inward), inward, 0.5)
    out = []
    for j in (1, 2):
        w = np.where(sa == j, 0.0 + (1.0 - s), 0.0)
        w = np.where(sb == j, w + s, w)
        w = (1 - inward) * w
        out.append(np.where(so == j, w + inward, w))
    return out[0], out[1]


def face_jump(scene, feats, s, nrm, min_weight):
    """L(-n side) - L(+n side) at the edge points of triangle-edge samples
    `s` (Mitsuba's projective integrators do the same): each side shows the
    edge's own nearest triangle covering it, shaded right at the edge point
    P with the Whitted radiance (its reflected and refracted children
    traced on), or, where no triangle of the edge covers it, the radiance
    of the camera ray going on past P; 0 where something hides P from the
    camera. Taking the two sides at P itself, not on rays a small screen
    distance away, keeps other edges out of the jump: faces next to a
    silhouette seen nearly edge-on project thinner than any such distance,
    and rays beside a hidden crease near a silhouette straddle the
    silhouette (issue 21: a silhouette counted twice or three times).
    nrm : (m, 2) the samples' screen normals."""
    t = T()
    view = View(scene.camera)
    h = scene.host
    m = len(s["rows"])
    A, B = tri_vertices(h, s["rows"], s["sa"], s["sb"])
    P = A + s["s"][:, None] * (B - A)
    pos, neg = s["pos"], s["neg"]
    step = FAR_SIDE[t.double] * view.sy          # FAR_SIDE radians, in pixels
    far = ray_dirs(view, np.concatenate([s["x"] + step * nrm, s["x"] - step * nrm]))
    far /= rowwise.norm(far)[:, None]
    rows = np.concatenate([pos[0], neg[0]])
    mw = opaque_min_weight(min_weight)
    f = feats.replace(count_rays=False)
    (b1p, b2p), (b1n, b2n) = _barycentrics(h, pos, s["s"]), _barycentrics(h, neg, s["s"])
    # both sides' lanes, each group padded to w (replay.bucket)
    w = replay.bucket(m)
    pair = lambda a, b: np.concatenate([replay.padded(a, w), replay.padded(b, w)])
    tri_ref = pack_ref(TRIANGLE, 0) + np.maximum(rows, 0)
    with dr.suspend_grad():
        jump = replay.stage(
            scene, ("face jump", f), _face_jump_body(f),
            replay.vec3(pair(P, P), 2 * w), replay.mask(pair(pos[0] >= 0, neg[0] >= 0), 2 * w),
            replay.index(pair(tri_ref[:m], tri_ref[m:]), 2 * w),
            replay.scalar(pair(b1p, b1n), 2 * w), replay.scalar(pair(b2p, b2n), 2 * w),
            replay.vec3(pair(far[:m], far[m:]), 2 * w), mw)
        return replay.head(jump, m)


def _face_jump_body(f):
    """face_jump's device stage: (sc, P, has, ref, b1, b2, far, min_weight)
    -> the jump of each of the w samples, whose 2w lanes are the +n sides
    then the -n sides: P the edge point, has whether the side has a face
    (its triangle ref and barycentrics of P), far the ray past P."""
    def body(sc, Pd, has, ref_rows, b1, b2, dfar, mw):
        t = T()
        w2 = dr.width(Pd)
        w = w2 // 2
        o = sc.camera.origin + dr.zeros(t.Array3f, w2)
        q = Pd - o
        tP = dr.norm(q)
        d = q / tP
        # --- is P in view? (one shadow-like ray per sample) ---
        idx = dr.arange(t.UInt32, w)
        o1, d1, t1 = dr.gather(t.Array3f, o, idx), dr.gather(t.Array3f, d, idx), \
            dr.gather(t.Float, tP, idx)
        hidden = any_hit(sc, f, o1, d1, t1 * (1.0 - PAST_EDGE[t.double]))
        # --- each side's own triangle, shaded at P ---
        ref = dr.select(has, ref_rows, INVALID_REF)
        hit = PrelimHit(dr.select(has, tP, dr.inf), ref, b1, b2)
        si = surface_interaction(sc, f, o, d, hit)
        sh = shade_hit(sc, f, si, d, has)
        kids = (f.reflection or f.refraction) and f.nbounces > 0
        # --- one Whitted launch: the rays past P, and the faces' children ---
        n2 = dr.opaque(t.UInt32, w2)
        groups = 3 if kids else 1
        dr.eval(sh.contrib, sh.kr, sh.kt, sh.o_r, sh.d_r, sh.o_t, sh.d_t, d, tP)
        i = dr.arange(t.UInt32, groups * w2)
        g = i // n2
        j = i - g * n2
        # the ray past P: from the camera, FAR_SIDE (radians) beside P on the
        # far side, where the edge's own triangles do not reach (it started
        # at (1 + PAST_EDGE) |P| before, and skipped a bumpy mesh's surface
        # right behind its silhouettes: a bunny's derivative 60% off at 1e-3)
        rd = dr.gather(t.Array3f, dfar, j)
        ro = sc.camera.origin + dr.zeros(t.Array3f, groups * w2)
        act = ~dr.gather(t.Bool, has, j)
        depth = dr.zeros(t.UInt32, groups * w2)
        if kids:
            hj = dr.gather(t.Bool, has, j)
            kr, kt = dr.gather(t.Float, sh.kr, j), dr.gather(t.Float, sh.kt, j)
            is_r, is_t = g == 1, g == 2
            ro = dr.select(is_r, dr.gather(t.Array3f, sh.o_r, j),
                           dr.select(is_t, dr.gather(t.Array3f, sh.o_t, j), ro))
            rd = dr.select(is_r, dr.gather(t.Array3f, sh.d_r, j),
                           dr.select(is_t, dr.gather(t.Array3f, sh.d_t, j), rd))
            act = dr.select(g == 0, act, hj & (dr.select(is_r, kr, kt) > mw))
            depth = dr.select(g == 0, depth, 1)
        Lr = radiance(sc, f, ro, rd, active=act, min_weight=mw, depth=depth)
        Lr = dr.select(act, Lr, 0.0)
        dr.eval(Lr)
        k2 = dr.arange(t.UInt32, w2)
        L = dr.gather(t.Array3f, Lr, k2)
        if f.mode == "binary":                    # a hit is 1 (the coursework's mode)
            L_face = dr.full(t.Array3f, 1.0, w2)
        elif kids:
            L_face = sh.contrib + sh.kr * dr.gather(t.Array3f, Lr, k2 + n2) + \
                sh.kt * dr.gather(t.Array3f, Lr, k2 + 2 * n2)
        else:
            L_face = sh.contrib
        L = dr.select(has, L_face, L)
        dr.eval(L)
        w_o = dr.opaque(t.UInt32, w)
        jump = dr.gather(t.Array3f, L, idx + w_o) - dr.gather(t.Array3f, L, idx)
        ok = ~hidden & dr.isfinite(jump.x) & dr.isfinite(jump.y) & dr.isfinite(jump.z)
        jump = dr.select(ok, jump, 0.0)
        dr.eval(jump)
        return jump
    return body


def splat(term, x, W, H, tile_inverse=None):
    """Add per-sample values `term` (Array3f) to the pixels holding image
    positions x (m, 2) of a W x H image (row-major, or tile order through
    `tile_inverse`). Returns the image (Array3f per pixel)."""
    t = T()
    pix = np.clip(np.floor(x[:, 1]), 0, H - 1).astype(np.int64) * W + \
        np.clip(np.floor(x[:, 0]), 0, W - 1).astype(np.int64)
    if tile_inverse is not None:
        pix = np.asarray(tile_inverse)[pix]
    out = dr.zeros(t.Array3f, W * H)
    dr.scatter_add(out, term, uint_array(pix))
    return out


def concat(parts):
    """One Float of the Floats `parts`, in order. Not dr.concat: it writes
    the second part at its offset as a literal, so a kernel per part size
    (a fit whose edge sample counts changed every step compiled a kernel
    every step); the offset here is opaque."""
    out = parts[0]
    for p in parts[1:]:
        out = _concat(out, p)
    return out


def primary_edge_term(scene, feats, seed, density=DEFAULT_EDGE_SAMPLES, min_weight=None,
                      tile_inverse=None):
    """The boundary term of the image (Array3f per pixel, in tile order when
    `tile_inverse` (row-major pixel -> tile position, numpy) is given, else
    row-major), 0 in value with the derivative of the primary silhouettes;
    None when nothing applies. Also returns a stats dict."""
    t = T()
    if feats.lens:
        return None, None      # a pinhole projection: tracer.diff.chain_edges takes the thin lens
    shapes = getattr(scene, "_ad_shapes", None)
    smp = sample_edges(scene, feats, density, seed, shapes)
    if smp is None:
        return None, None
    view = View(scene.camera)
    W, H = view.W, view.H
    parts, kinds = [], []
    for kind in ("tri", "sph", "cyl", "rim"):
        s = smp[kind]
        if s is None or len(s["w"]) == 0:
            continue
        kinds.append(kind)
        tan = s["tangent"] / rowwise.norm(s["tangent"])[:, None]
        parts.append((s, s["x"], np.stack([-tan[:, 1], tan[:, 0]], axis=1), s["w"]))
    if not parts:
        return None, None
    # --- the jump: the triangles' own faces at their edge points; two
    # detached primary rays across a sphere's outline ---
    # (before the differentiable screen positions below: replayed stages
    # (tracer.diff.replay) record at a fit's first step, and values created
    # before a recording fused into other kernels then than at later steps)
    x = np.concatenate([p[1] for p in parts])
    m = len(x)
    # (the triangles' part comes first, then every curve in one launch)
    jumps = [face_jump(scene, feats, smp["tri"], parts[0][2], min_weight)] \
        if kinds[0] == "tri" else []
    curves = [p for kind, p in zip(kinds, parts) if kind != "tri"]
    if curves:
        jumps.append(jump_across(scene, feats, np.concatenate([p[1] for p in curves]),
                                 np.concatenate([p[2] for p in curves]), min_weight))
    jump = jumps[0] if len(jumps) == 1 else t.Array3f(*[concat([j[c] for j in jumps])
                                                        for c in range(3)])
    # --- each sample's screen position, differentiably ---
    vns = []
    for s, _, nrm, _ in parts:
        P = edge_points(scene, s, scene.camera.origin)
        px, py = view.project_ad(P, scene.camera)
        vns.append((px - dr.detach(px)) * float_array(nrm[:, 0]) +
                   (py - dr.detach(py)) * float_array(nrm[:, 1]))
    vn = concat(vns)
    wts = np.concatenate([p[3] for p in parts])
    out = splat(jump * (vn * float_array(wts)), x, W, H, tile_inverse)
    stats = {"edge_samples": m, "edge_length_px": smp["total_length"],
             "edge_density": density}
    return out, stats


def _concat(a, b):
    t = T()
    na, nb = dr.width(a), dr.width(b)
    out = dr.zeros(t.Float, na + nb)
    dr.scatter(out, a, dr.arange(t.UInt32, na))
    dr.scatter(out, b, dr.arange(t.UInt32, nb) + dr.opaque(t.UInt32, na))
    return out
