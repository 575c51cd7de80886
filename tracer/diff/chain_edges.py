"""Derivatives of the edges and shadow boundaries seen in mirrors and
through glass, by line sampling in the image with a search for the
discontinuities.

tracer.diff.edges projects silhouette edges onto the screen, which a pinhole
camera makes easy for the surfaces it sees directly. Seen through a
specular chain (a mirror, a glass sphere) an edge's image is the solution
of a specular path problem; instead of solving it, this module finds the
edges' images where they cut sample lines:

* per pixel one horizontal and one vertical line across it (at a random
  offset; `lines` of each per pixel), and per line one chain through the
  Whitted tree: at each dielectric it follows the reflected child with
  probability q = clamp(kr / (kr + kt), 0.1, 0.9) at the line's midpoint,
  the same choices for every point of the line, dividing by the choices'
  probability (so the sum over chains is the tree, and a choice never
  flips along a line: it is not a discontinuity of the chain);
* K_POINTS + 1 points along the line are walked (detached) and each
  vertex's record kept: its shape id and which point lights are hidden
  from it (a shadow ray per light, the first SHADOW_LIGHTS lights). Where
  two neighbours first differ at vertex k >= 1 (k = 0 is tracer.diff.edges'
  and tracer.diff.shadow_edges' part: what the camera sees directly) the
  interval is bisected BISECT times on the host;
* at the bracket [a, b] the crossing's jump is ``W_k (L(r_k(a)) -
  L(r_k(b)))``: W_k the chain's weight up to vertex k and L the Whitted
  radiance of the chain's k-th ray on either side (the tree from depth k:
  its expectation, no noise in the jump);
* its motion comes from an edge function g of the occluding primitive at
  vertex k (the nearer of the two sides' hits): for a triangle the
  barycentric of the edge the ray grazes, for a sphere r - distance(ray,
  centre), evaluated on the chain's k-th ray replayed through the same
  primitives (tracer.geometry's ``moving`` re-intersection, so the chain
  carries the gradients of the refractive index and of the geometry).
  Where the shape is the same on both sides but a light is hidden on one,
  it is a shadow boundary: its occluder (the shadow ray's hit on the side
  in shadow) owns it, and g is evaluated on the ray from the replayed
  vertex point to the light (so a moving light, occluder or receiver all
  move it). g's
  image gradient (g_x, g_y) comes from central differences of replays at
  x +- H_GRAD;
* by Reynolds' theorem on a line the crossing contributes ``(L_a - L_b)
  dx_c/dtheta`` with ``dx_c/dtheta = -g_theta / g_x``; the horizontal and
  vertical lines are combined with balance weights |g_x| and |g_y| (a
  curve of normal n cuts horizontal lines at a rate |n_x| per length and
  vertical ones at |n_y|), which gives the per-crossing term
  ``W_k (L_a - L_b) (-(g - detach g)) sign(g_along) / (|g_x| + |g_y|)``,
  scatter-added into the line's pixel. It is 0 in value, so the image is
  bit for bit the one without it.

Unbiased up to what the search misses: two crossings between neighbouring
points (features narrower than 1/K_POINTS px), edges where the chain's
shape does not change (a mesh occluding itself), and chains through
cylinders (their hit point does not follow a moving ray; such crossings
are dropped; cylinders also as shadow receivers; as occluders they have
their edge functions). Where the occluder has several edges near the
crossing (a triangle's corner, a cylinder's tangent line meeting its rim),
the edge function used is the candidate that changes sign across the
crossing (_pick_candidate); the nearest-barycentric guess before gave a
cylinder's shadow corners motions 10-400x too large.

With a thin lens (features.lens) every line gets one lens point (uniform
on the disk, as the renderer's) and the term also takes the edges and
shadow boundaries seen directly (k = 0), which tracer.diff.edges and
tracer.diff.shadow_edges project through a pinhole; every pixel gets lines
then (a defocused edge lies elsewhere for every lens point, so no pilot
finds it).

Measured: tests/diff/test_chain_edges.py.
"""
from dataclasses import dataclass

import drjit as dr
import numpy as np

from ..camera import camera_rays
from . import gradients
from .edges import concat, splat
from ..scene.upload import float_array, uint_array
from ..sampling import concentric_disk
from ..accel.traverse import PrelimHit, closest_hit
from ..geometry import CYLINDER, INDEX_MASK, SPHERE, TRIANGLE, TYPE_SHIFT, cylinder, sphere, \
    triangle
from ..geometry.quadratic import quadric_roots
from ..geometry.interaction import surface_interaction
from ..geometry.offset import spawn_to
from ..integrators.shading import shade_hit, trace
from ..integrators.whitted import opaque_min_weight, radiance
from ..types import T
from . import replay

K_POINTS = 8          # intervals per line of the coarse search
BISECT = 12           # the bracket ends 2^-BISECT / K_POINTS px apart
SPLIT_BITS = 4        # each search step splits a bracket into 2^SPLIT_BITS
SPLIT = 1 << SPLIT_BITS
H_GRAD = 1e-2         # pixels: step of the central differences of g
Q_MIN = 0.1           # the least probability of either child at a dielectric
DEFAULT_LINES = 8     # lines of each direction per pixel near a chain edge
CHUNK_LANES = 1 << 20  # walks run over at most this many points at once

MISS, DEAD = -1, -2   # vertex records: the ray left the scene / the chain ended before
SHADOW_LIGHTS = 8     # shadow boundaries seen through chains: of the first this many lights


class _Walk:
    """Per-vertex records of walks (lists over vertices 0..nb): ``shape``
    the vertex's record (shape id << 32 | hidden-light bits), ``sid`` the
    shape id (numpy int64), and with keep=True the device hits, rays,
    weights and each light's occluder hit (``shadow``)."""

    def __init__(self):
        self.shape, self.sid, self.hits, self.rays, self.W, self.shadow = [], [], [], [], [], []

    def record(self, shp, hidden, n=None):
        if shp is None:
            sid, bits = np.full(n, DEAD, np.int64), np.zeros(n, np.int64)
        else:
            sid = np.asarray(shp.numpy(), np.int64)
            bits = np.asarray(hidden.numpy(), np.int64)
        self.sid.append(sid)
        self.shape.append(sid * (1 << 32) + bits)

    def halves(self, m):
        """The walks of lanes [0, m) and [m, 2m) as two _Walks (one walk of
        both bracket ends: each walk's Python tracing costs more than its lanes)."""
        t = T()
        out = []
        for base in (0, m):
            idx = dr.arange(t.UInt32, m) + dr.opaque(t.UInt32, base)
            h = _Walk()
            h.sid = [s[base:base + m] for s in self.sid]
            h.shape = [s[base:base + m] for s in self.shape]
            h.hits = [_take_hit(p, idx) for p in self.hits]
            h.shadow = [[_take_hit(p, idx) for p in ps] for ps in self.shadow]
            h.rays = [(_take(o, idx), _take(d, idx)) for o, d in self.rays]
            h.W = [_take(w, idx) for w in self.W]
            out.append(h)
        return out


def _shadows(scene, f, si, active, n_lights):
    """Which of the first n_lights point lights are hidden from the hits si
    (UInt32 bits), and each one's occluder (PrelimHit: the nearest
    primitive between the hit and the light)."""
    t = T()
    n = dr.width(si.t)
    bits = dr.zeros(t.UInt32, n)
    occluders = []
    for li in range(n_lights):
        lp = dr.gather(t.Array3f, scene.light_p, dr.full(t.UInt32, li, n), active)
        o, d, tmax = spawn_to(si.p, si.p_err, si.n, lp)
        occ = closest_hit(scene, f, o, d, tmax, active)
        bits |= dr.select(active & occ.valid, t.UInt32(1 << li), 0)
        occluders.append(occ)
    return bits, occluders


def _walk(scene, f, X, Y, bits, q_r, min_weight, keep=False, U=None, n_lights=0, lens=(None, None)):
    """Detached chains from image positions (X, Y) (Floats). Each vertex's
    record (``out.shape``) is its shape id and, for the first `n_lights`
    point lights (at most SHADOW_LIGHTS), one bit per light that is hidden
    from it (shape << 32 | bits). bits (UInt32):
    the child taken at each vertex (bit k set: reflected), q_r: list of
    Floats, the probability of the reflected child at each vertex. With
    U (list of Floats) instead the choices are drawn here (bit k = U[k] <
    q_r[k], q_r from this walk's own kr / (kr + kt), clamped to
    [Q_MIN, 1 - Q_MIN], 1/2 where the vertex has no child) and returned.

    Each vertex is one device stage replayed from a recording
    (tracer.diff.replay): the lanes padded to a bucketed width w (the
    padded ones not alive), the records read back and kept for the n lanes."""
    t = T()
    nb = f.nbounces
    n = dr.width(X)
    w = replay.bucket(n)
    out = _Walk()
    drawn = U is not None
    lens_on = lens[0] is not None
    last_lane = dr.opaque(t.UInt32, n - 1)
    pad = lambda x: dr.gather(type(x), x, dr.minimum(dr.arange(t.UInt32, w), last_lane))
    idx = dr.arange(t.UInt32, n)
    take = lambda x: dr.gather(type(x), x, idx)
    with dr.suspend_grad():
        o, d = pad(t.Float(X)), pad(t.Float(Y))             # vertex 0 starts from (X, Y)
        lx, ly = (pad(t.Float(lens[0])), pad(t.Float(lens[1]))) if lens_on else \
            (dr.zeros(t.Float, 1), dr.zeros(t.Float, 1))
        alive = dr.arange(t.UInt32, w) < dr.opaque(t.UInt32, n)
        W = dr.full(t.Float, 1.0, w)         # chain weight / choice probability
        Wt = dr.full(t.Float, 1.0, w)        # the tree's weight (its min_weight cut)
        bits = dr.zeros(t.UInt32, w) if drawn else pad(bits)
        q_out = []
        state = replay.state_of(scene)       # (one scene for every vertex)
        for k in range(nb + 1):
            last = k == nb
            q_k = dr.zeros(t.Float, 1) if last else pad(t.Float(U[k] if drawn else q_r[k]))
            r = replay.stage(scene, ("chain walk", f, k, n_lights, lens_on, drawn, last),
                             _vertex(f, k, n_lights, lens_on, drawn, last),
                             o, d, lx, ly, alive, W, Wt, bits, q_k, min_weight, state=state)
            shp, hidden, occ, hit, ray, W_in = r[:6]
            if keep:
                kept = ([take(a) for a in hit], [take(a) for a in ray], take(W_in),
                        [[take(a) for a in h] for h in occ])
                dr.eval(kept)
                out.hits.append(PrelimHit(*kept[0]))
                out.rays.append(tuple(kept[1]))
                out.W.append(kept[2])
                out.shadow.append([PrelimHit(*h) for h in kept[3]])
            out.record(take(shp), take(hidden))
            if last:
                break
            o, d, alive, W, Wt, bits, qk = r[6:]
            q_out.append(qk)
            if not dr.any(alive):             # every chain has ended: the rest is DEAD
                for j in range(k + 1, nb + 1):
                    out.record(None, None, n)
                    if keep:
                        out.shadow.append([PrelimHit.miss(n)] * n_lights)
                        out.hits.append(PrelimHit.miss(n))
                        out.rays.append((take(o), take(d)))
                        out.W.append(dr.zeros(t.Float, n))
                    if drawn and j < nb:
                        q_out.append(dr.full(t.Float, 0.5, w))
                break
        out.bits = take(bits)
        out.q_r = [take(q) for q in q_out] if drawn else q_r
    return out


def _vertex(f, k, n_lights, lens_on, drawn, last):
    """_walk's device stage at vertex k: (sc, o, d, lx, ly, alive, W, Wt,
    bits, q_k, min_weight) -> (shape record, hidden-light bits, each light's
    occluder hit fields, the hit's fields, the ray, W) and but at the last
    vertex (o, d, alive, W, Wt, bits, q_k) of the next one; at vertex 0 (o,
    d) are the image positions (X, Y) (and lx, ly the lens points). q_k :
    the reflected child's probability, or with `drawn` the uniform that
    picks the child (the probability then comes from the hit)."""
    def body(sc, o, d, lx, ly, alive, W, Wt, bits, q_k, mw):
        t = T()
        n = dr.width(alive)
        if k == 0:
            zero = dr.zeros(t.UInt32, n)
            o, d = camera_rays(sc.camera, f, zero, zero, o, d, *((lx, ly) if lens_on else ()))
        hit, si = trace(sc, f, o, d, alive)
        shp = dr.select(alive, dr.select(hit.valid, si.shape, MISS), DEAD)
        hidden, occluders = _shadows(sc, f, si, alive & hit.valid, n_lights)
        rec = (shp, hidden, [(h.t, h.prim_ref, h.b1, h.b2) for h in occluders],
               (t.Float(hit.t), t.UInt32(hit.prim_ref), t.Float(hit.b1), t.Float(hit.b2)),
               (t.Array3f(o), t.Array3f(d)), t.Float(W))
        if last:
            dr.eval(rec)
            return rec
        sh = shade_hit(sc, f, si, d, alive & hit.valid)
        if drawn:
            tot = sh.kr + sh.kt
            p = dr.select(tot > 0, sh.kr / dr.select(tot > 0, tot, 1.0), 0.5)
            qk = dr.clip(p, Q_MIN, 1.0 - Q_MIN)
            choose = q_k < qk
            bits = bits | dr.select(choose, t.UInt32(1 << k), 0)
        else:
            choose = ((bits >> k) & 1) == 1
            qk = q_k
        prob = dr.select(choose, qk, 1.0 - qk)
        kw = dr.select(choose, sh.kr, sh.kt)
        alive = alive & hit.valid & (kw > 0) & (Wt * kw > mw)
        W = W * kw / prob
        Wt = Wt * kw
        o = dr.select(choose, sh.o_r, sh.o_t)
        d = dr.select(choose, sh.d_r, sh.d_t)
        nxt = (o, d, alive, W, Wt, bits, t.Float(qk))
        dr.eval(rec, nxt)
        return rec + nxt
    return body


def _fields(w):
    hits = w.hits + [h for hs in w.shadow for h in hs]
    return [w.rays, w.W] + [(h.t, h.prim_ref, h.b1, h.b2) for h in hits]


def _first_diff(sa, sb):
    """Per lane: the first vertex whose records differ (nb + 1 where none),
    and whether that difference is an edge (both sides traced there)."""
    A, B = np.stack(sa), np.stack(sb)         # (nb + 1, n)
    diff = A != B
    k = np.where(diff.any(0), np.argmax(diff, 0), len(A))
    kk = np.minimum(k, len(A) - 1)
    cols = np.arange(A.shape[1])
    dead = DEAD * (1 << 32)
    real = (k < len(A)) & (A[kk, cols] != dead) & (B[kk, cols] != dead)
    return k, real


def _replay(scene, f, X, Y, hits, bits, k, lens=(None, None)):
    """The chain's k-th ray (o, d) from image positions (X, Y) through the
    primitives `hits` (one PrelimHit per vertex, lanes' own), re-intersected
    so that the ray follows the scene's values (and X, Y), and the point p
    where it meets hits[k]. k: UInt32 per lane (<= nbounces; unrolled to
    nbounces whatever the lanes' k, so the kernel does not depend on them).
    lens: the lanes' thin-lens points (Floats), (None, None) for a pinhole."""
    t = T()
    n = dr.width(X)
    zero = dr.zeros(t.UInt32, n)
    o, d = camera_rays(scene.camera, f, zero, zero, X, Y, *lens)
    p = dr.zeros(t.Array3f, n)
    kmax = f.nbounces
    for j in range(kmax + 1):
        on = k > j
        h = hits[j]
        if f.spheres:
            # a sphere hit's value comes from its t (moving=True changes only
            # the derivative): the replayed ray's own root, not the recorded one
            is_sph = (k >= j) & ((h.prim_ref >> TYPE_SHIFT) == SPHERE)
            c, r, _ = sphere.gather(scene, h.prim_ref & INDEX_MASK, is_sph)
            with dr.suspend_grad():
                t_own = sphere._root_near(o, d, c, r, h.t)
            h = PrelimHit(dr.select(is_sph, t_own, h.t), h.prim_ref, h.b1, h.b2)
        si = surface_interaction(scene, f, o, d, h, moving=True)
        p = dr.select(k == j, si.p, p)
        if j == kmax:
            break
        sh = shade_hit(scene, f, si, d, on)
        take = ((bits >> j) & 1) == 1
        o = dr.select(on, dr.select(take, sh.o_r, sh.o_t), o)
        d = dr.select(on, dr.select(take, sh.d_r, sh.d_t), d)
    return o, d, p


def _edge_functions(scene, ref, b1, o, d):
    """The candidate edge functions g of the occluding primitive `ref` for
    rays (o, d), each > 0 on the primitive's side of its edge (NaN where a
    primitive has fewer): a triangle's three barycentrics (of the ray's
    crossing of its plane); a sphere's radius - distance of the ray's line
    from the centre; a cylinder's (b1: the part hit) body: 1 - distance of
    the ray's line from the axis / r (a tangent line) and 1 - |z| / h of the
    body hit (a rim), a cap: 1 - distance of the ray's cap-plane point from
    the cap's centre / r (its rim). Which one the ray grazes is decided by
    the caller: the one that changes sign across the crossing."""
    t = T()
    kind = ref >> TYPE_SHIFT
    idx = ref & INDEX_MASK
    nan = dr.full(t.Float, dr.nan, dr.width(ref))
    is_tri = kind == TRIANGLE
    v0, v1, v2 = triangle.gather(scene, idx, is_tri)
    s = [dr.dot(d, dr.cross(v1 - o, v2 - o)), dr.dot(d, dr.cross(v2 - o, v0 - o)),
         dr.dot(d, dr.cross(v0 - o, v1 - o))]
    tot = s[0] + s[1] + s[2]
    g = [dr.select(is_tri, sj / tot, nan) for sj in s]
    k4 = idx * 4
    is_sph = kind == SPHERE
    c = t.Array3f(*[dr.gather(t.Float, scene.sph_f, k4 + i, is_sph) for i in range(3)])
    r = dr.abs(dr.gather(t.Float, scene.sph_f, k4 + 3, is_sph))
    g[0] = dr.select(is_sph, r - dr.norm(dr.cross(c - o, d)) / dr.norm(d), g[0])
    if len(scene.host.cyl_r):
        is_cyl = kind == CYLINDER
        body = is_cyl & (b1 == cylinder.PART_BODY)
        cc, ca, cr, ch, _ = cylinder.gather(scene, idx, is_cyl)
        nrm = dr.cross(d, ca)
        g_side = 1.0 - dr.abs(dr.dot(cc - o, nrm)) / (dr.norm(nrm) * cr)
        f = o - cc
        fp, dp = f - dr.dot(f, ca) * ca, d - dr.dot(d, ca) * ca
        _, tn, _ = quadric_roots(fp, dp, cr * cr)
        g_rim = 1.0 - dr.abs(dr.dot(f + tn * d, ca)) / ch
        cap = cc + dr.select(b1 == cylinder.PART_TOP, ch, -ch) * ca
        tc = dr.dot(cap - o, ca) / dr.dot(d, ca)
        g_cap = 1.0 - dr.norm(o + tc * d - cap) / cr
        g[0] = dr.select(is_cyl, dr.select(body, g_side, g_cap), g[0])
        g[1] = dr.select(body, g_rim, dr.select(is_cyl, nan, g[1]))
        g[2] = dr.select(is_cyl, nan, g[2])
    return g


def _pick_candidate(gp, gm):
    """Per crossing, the candidate whose edge function changes sign between
    the replays just before and after it along its line (gp, gm: (C, m)),
    the one whose zero lies nearest the crossing where several do; -1 where
    none does (a corner: dropped)."""
    with np.errstate(invalid="ignore", divide="ignore"):
        change = np.isfinite(gp) & np.isfinite(gm) & (np.sign(gp) != np.sign(gm)) & (gp != gm)
        off = np.where(change, np.abs((gp + gm) / (gp - gm)), np.inf)
    best = np.argmin(off, 0)
    return np.where(np.isfinite(off.min(0)), best, -1)


def _cat3(a, b):
    return T().Array3f(*[concat([a[i], b[i]]) for i in range(3)])


def _pick(records, k):
    """records[k] per lane (k: UInt32), for a list of device values."""
    out = records[0]
    for j in range(1, len(records)):
        out = dr.select(k == j, records[j], out)
    return out


class _Lines:
    """Sample lines: `lines` horizontal and `lines` vertical ones across each
    of `pixels` (row-major indices of a W-wide image), at stratified random
    offsets."""

    def __init__(self, W, pixels, lines, rng):
        self.lines = lines
        self.pix = np.repeat(pixels, 2 * lines)
        self.vert = np.tile(np.repeat([0, 1], lines), len(pixels))
        strat = np.tile(np.arange(lines), 2 * len(pixels))
        self.off = (strat + rng.random(len(self.pix))) / lines
        self.lens = None
        self.px = (self.pix % W).astype(np.float64)
        self.py = (self.pix // W).astype(np.float64)
        self.n = len(self.pix)

    def lens_of(self, line):
        """The thin-lens points (Floats) of lines `line`, (None, None) without a lens."""
        if self.lens is None:
            return None, None
        return float_array(self.lens[0][line]), float_array(self.lens[1][line])

    def points(self, line, s):
        """Image positions (host float64) of parameter s along lines `line`."""
        h = self.vert[line] == 0
        return (np.where(h, self.px[line] + s, self.px[line] + self.off[line]),
                np.where(h, self.py[line] + self.off[line], self.py[line] + s))


def _chunks(n, per):
    """Index ranges of at most CHUNK_LANES // per of n lines (a walk's
    records for every lane are held at once: a 640x480 thin-lens render's
    lines would need some 44M lanes)."""
    step = max(1, CHUNK_LANES // per)
    return [np.arange(a, min(n, a + step)) for a in range(0, n, step)]


# --- the stages of chain_edge_term: setup -> pilot -> search -> refine ->
# classify -> kept -> jump -> motion -> splat. Each takes and returns small
# named records. The device work (uploads, gathers, evaluations) runs in the
# order of the one function they were cut from: which kernels launch, and
# what fuses into them, depends on that order; keep it. ---

@dataclass
class _Setup:
    """What every stage reads: the features as given (`feats`: the jump's
    radiance takes its shadows) and as the walks take them (`f`), the opaque
    min weight `mw` and the caller's `min_weight`, the host rng, lines of each
    direction per pixel, the lights whose shadow boundaries count (n_lights),
    the first vertex taken (k_min) and the image size."""
    feats: object
    f: object
    mw: object
    min_weight: object
    rng: object
    lines: int
    n_lights: int
    k_min: int
    nb: int
    W: int
    H: int


@dataclass
class _Found:
    """The coarse search's result: the intervals (line * K_POINTS + i) whose
    ends first differ at a vertex k >= k_min (cand), their k, the records of
    their left ends (shape_a: a list over vertices), walk_at(line, s, keep)
    (a walk along the lines with their chains) and the lines' child bits."""
    cand: np.ndarray
    k: np.ndarray
    shape_a: list
    walk_at: object
    bits: np.ndarray


@dataclass
class _Brackets:
    """Each candidate's line and its bracket [sa, sb] (line parameters)."""
    line: np.ndarray
    sa: np.ndarray
    sb: np.ndarray


@dataclass
class _Crossings:
    """The walks at the brackets' ends (wa, wb: _Walks with device records),
    each crossing's vertex k (clipped to nbounces), whether it is kept (ok),
    a shadow boundary (shadow) and of which light (light), whether side a
    owns it (own_a) and the owner's primitive reference (own_ref); through
    a cylinder: the crossings left out because their chain passes a
    cylinder before the crossing (or a cylinder receives the shadow)."""
    wa: _Walk
    wb: _Walk
    k: np.ndarray
    ok: np.ndarray
    shadow: np.ndarray
    light: np.ndarray
    own_a: np.ndarray
    own_ref: np.ndarray
    through_cylinder: int


@dataclass
class _Kept:
    """The kept crossings' device records: sel (their indices among the
    crossings), line (their lines), kd (vertex k), idx (sel as UInt32),
    hits (side a's PrelimHit per vertex), bits (the chains' child bits), Wk
    (the chain weight up to vertex k), own and part (the owner's primitive
    and its hit record b1), is_shadow and li (the shadow boundary's light)."""
    sel: np.ndarray
    line: np.ndarray
    kd: object
    idx: object
    hits: list
    bits: object
    Wk: object
    own: object
    part: object
    is_shadow: object
    li: object

    @property
    def m(self):
        return len(self.sel)


@dataclass
class _Motion:
    """move: -(g - detach g) of each kept crossing's edge function (0 in
    value, its derivative the crossing's motion); wgt: the balance weight
    sign(g_along) / (|g_x| + |g_y|) / lines (host, 0 where dropped); dropped:
    how many crossings got no weight."""
    move: object
    wgt: np.ndarray
    dropped: int


def _search(scene, cfg, L):
    """One chain per line, chosen at its midpoint, and the coarse search
    along it (_Found). The walks run in chunks; only the candidates'
    records are kept."""
    f, mw, rng, n_lights, nb = cfg.f, cfg.mw, cfg.rng, cfg.n_lights, cfg.nb
    U = [rng.random(L.n) for _ in range(nb)]
    X, Y = L.points(np.arange(L.n), np.full(L.n, 0.5))
    if f.lens:
        # one lens point per line (uniform on the disk, as the renderer's):
        # the line integrates the image over the pixel at that lens point
        lx, ly = concentric_disk(float_array(rng.random(L.n)), float_array(rng.random(L.n)))
        L.lens = (np.asarray(lx.numpy(), np.float64), np.asarray(ly.numpy(), np.float64))
    bits_np = np.zeros(L.n, np.uint32)
    q_np = [np.zeros(L.n) for _ in range(nb)]
    for c in _chunks(L.n, 1):
        mid = _walk(scene, f, float_array(X[c]), float_array(Y[c]), None, None, mw, U=[float_array(u[c]) for u in U],
                    n_lights=n_lights, lens=L.lens_of(c))
        bits_np[c] = mid.bits.numpy()
        for q, qc in zip(q_np, mid.q_r):
            q[c] = qc.numpy()

    def walk_at(line, s, keep=False):
        X, Y = L.points(line, s)
        return _walk(scene, f, float_array(X), float_array(Y), uint_array(bits_np[line]), [float_array(q[line]) for q in q_np],
                     mw, keep=keep, n_lights=n_lights, lens=L.lens_of(line))

    P = K_POINTS + 1
    cand, k_cand, shape_a = [], [], []
    for c in _chunks(L.n, P):
        coarse = walk_at(np.repeat(c, P), np.tile(np.arange(P) / K_POINTS, len(c)))
        S = np.stack(coarse.shape).reshape(nb + 1, len(c), P)
        k, real = _first_diff([S[j, :, :-1].ravel() for j in range(nb + 1)],
                              [S[j, :, 1:].ravel() for j in range(nb + 1)])
        hit = np.flatnonzero(real & (k >= cfg.k_min))
        cand.append(c[0] * K_POINTS + hit)
        k_cand.append(k[hit])
        shape_a.append(S[:, :, :-1].reshape(nb + 1, -1)[:, hit])
    return _Found(np.concatenate(cand), np.concatenate(k_cand),
                  list(np.concatenate(shape_a, axis=1)), walk_at, bits_np)


def _setup(scene, feats, seed, lines, min_weight):
    """The term's _Setup; None when nothing applies (binary mode, no
    primitives, neither a specular chain nor a thin lens)."""
    nb = feats.nbounces
    # With a thin lens this term also takes what the camera sees directly
    # (vertex 0: silhouettes and shadow boundaries), which tracer.diff.edges and
    # tracer.diff.shadow_edges project through a pinhole only.
    k_min = 0 if feats.lens else 1
    chains = nb > 0 and (feats.reflection or feats.refraction)
    if feats.mode == "binary" or scene.n_prims == 0 or not (chains or feats.lens):
        return None
    f = feats.replace(count_rays=False, shadows=False)
    mw = opaque_min_weight(min_weight)
    cam = scene.camera
    rng = np.random.default_rng([int(seed) & 0xFFFFFFFF, 0xC4A1])
    lines = int(DEFAULT_LINES if lines is None else lines)
    n_lights = min(scene.n_lights, SHADOW_LIGHTS) if feats.shadows else 0
    return _Setup(feats, f, mw, min_weight, rng, lines, n_lights, k_min, nb, cam.width, cam.height)


def _pilot(scene, cfg):
    """The pixels that get lines ((H, W) bool), None where the pilot finds
    no chain edge. A pilot (one line of each direction per pixel) finds the
    pixels near chain edges; the final lines go to those and their
    neighbours. With a thin lens a defocused edge lies elsewhere for every
    lens point: no pilot can say where, so every pixel gets the lines."""
    W, H = cfg.W, cfg.H
    if cfg.feats.lens:
        return np.ones((H, W), bool)
    pilot = _Lines(W, np.arange(W * H), 1, cfg.rng)
    cand = _search(scene, cfg, pilot).cand
    if len(cand) == 0:
        return None
    hot = np.zeros((H + 2, W + 2), bool)
    hit_pix = pilot.pix[cand // K_POINTS]
    for dy in (0, 1, 2):
        for dx in (0, 1, 2):
            hot[hit_pix // W + dy, hit_pix % W + dx] = True
    return hot[1:-1, 1:-1]


def _refine(found, nb):
    """Narrow each candidate's interval to a bracket 2^-BISECT / K_POINTS px
    wide (_Brackets). Each step splits a bracket into SPLIT (one walk of
    SPLIT - 1 points per bracket, the host decides): the same bracket as
    BISECT halvings in a quarter of the walks (each walk's Python tracing
    of the traversal, ~2 ms a vertex, was most of the term's time)."""
    cand, k_cur, shape_a, walk_at = found.cand, found.k, found.shape_a, found.walk_at
    line = cand // K_POINTS
    sa = (cand % K_POINTS) / K_POINTS
    sb = sa + 1.0 / K_POINTS
    n_c = len(cand)
    inner = np.arange(1, SPLIT) / SPLIT
    for _ in range(BISECT // SPLIT_BITS):
        pts = sa[:, None] + inner[None, :] * (sb - sa)[:, None]              # (n_c, SPLIT - 1)
        wm = walk_at(np.repeat(line, SPLIT - 1), pts.ravel())
        rec = np.stack(wm.shape).reshape(nb + 1, n_c, SPLIT - 1)
        left = np.concatenate([np.stack(shape_a)[:, :, None], rec], axis=2)   # point j - 1
        agree = np.stack([_first_diff(shape_a, [r[:, j] for r in rec])[0] > k_cur
                          for j in range(SPLIT - 1)], 1)                     # (n_c, SPLIT - 1)
        # the first point that no longer agrees with a through vertex k ends
        # the new bracket; the point before it starts it
        j = np.where(agree.all(1), SPLIT - 1, np.argmin(agree, 1))         # 0..SPLIT - 1
        cols = np.arange(n_c)
        new_a = left[:, cols, j]                                           # (nb + 1, n_c)
        s_all = np.concatenate([sa[:, None], pts, sb[:, None]], 1)
        sa, sb = s_all[cols, j], s_all[cols, j + 1]
        right = rec[:, cols, np.minimum(j, SPLIT - 2)]        # point j + 1 (where j < SPLIT - 1)
        kn, _ = _first_diff(list(new_a), list(right))
        k_cur = np.where(j < SPLIT - 1, kn, k_cur)      # (else [last point, b]: k unchanged)
        shape_a = list(new_a)
    return _Brackets(line, sa, sb)


def _host(hits, attr):
    """Field `attr` of a list of PrelimHits on the host: (len(hits), n) float64."""
    return np.stack([np.asarray(getattr(h, attr).numpy(), np.float64) for h in hits])


def _shadow_host(w, attr, dtype=np.float64):
    """Field `attr` of a _Walk's occluder hits on the host: (nb + 1, lights, n)."""
    return np.stack([np.stack([np.asarray(getattr(h, attr).numpy(), dtype) for h in hs])
                     for hs in w.shadow])


def _classify(found, br, cfg):
    """Walk both ends of every bracket (with their device records) and say
    what each crossing is (_Crossings). A shadow boundary where the vertex's
    shape is the same on both sides (its hidden-light bits differ): the
    occluder of the side in shadow owns it, for the lowest light that
    differs; else the nearer hit (a miss is at infinity) owns the
    visibility edge. Crossings whose chain passes a cylinder (its hit does
    not follow a moving ray), or that a cylinder receives as a shadow, are
    not kept; as the occluder a cylinder has its edge functions."""
    nb, line = cfg.nb, br.line
    wa, wb = found.walk_at(np.concatenate([line, line]), np.concatenate([br.sa, br.sb]),
                           keep=True).halves(len(line))
    kk, real = _first_diff(wa.shape, wb.shape)
    ok = real & (kk >= cfg.k_min) & (kk <= nb)
    kk = np.minimum(kk, nb)
    cols = np.arange(len(kk))
    refs, refs_b = _host(wa.hits, "prim_ref").astype(np.int64), _host(wb.hits, "prim_ref").astype(np.int64)
    shadow = np.stack(wa.sid)[kk, cols] == np.stack(wb.sid)[kk, cols]
    ba, bb = [np.stack(w.shape)[kk, cols] & 0xFFFFFFFF for w in (wa, wb)]
    flip = ba ^ bb
    light = np.where(shadow & (flip > 0), np.log2(np.maximum(flip & -flip, 1)).astype(np.int64), 0)
    shadow_a = ((ba >> light) & 1) == 1                       # side a is the one in shadow
    own_a = np.where(shadow, shadow_a, _host(wa.hits, "t")[kk, cols] <= _host(wb.hits, "t")[kk, cols])
    own_ref = np.where(own_a, refs[kk, cols], refs_b[kk, cols])
    if cfg.n_lights:
        occ_ref = np.where(own_a, _shadow_host(wa, "prim_ref", np.int64)[kk, light, cols],
                           _shadow_host(wb, "prim_ref", np.int64)[kk, light, cols])
        own_ref = np.where(shadow, occ_ref, own_ref)
    kinds = refs >> TYPE_SHIFT
    before = np.arange(nb + 1)[:, None] < (kk + shadow)[None, :]
    cyl = np.any(before & (kinds == CYLINDER), 0)
    through = int((ok & cyl & (own_ref != 0xFFFFFFFF)).sum())
    ok &= ~cyl
    ok &= own_ref != 0xFFFFFFFF
    return _Crossings(wa, wb, kk, ok, shadow, light, own_a, own_ref, through)


def _take(v, idx):
    """dr.gather of v's own type at idx."""
    return dr.gather(type(v), v, idx)


def _take_hit(h, idx):
    """A PrelimHit's fields gathered at idx."""
    return PrelimHit(_take(h.t, idx), _take(h.prim_ref, idx), _take(h.b1, idx), _take(h.b2, idx))


def _kept(cr, br, bits_np, cfg):
    """The device records of the kept crossings (_Kept)."""
    t = T()
    wa, wb, kk, light = cr.wa, cr.wb, cr.k, cr.light
    cols = np.arange(len(kk))
    sel = np.flatnonzero(cr.ok)
    kd = uint_array(kk[sel])
    idx = uint_array(sel)
    hits = [_take_hit(h, idx) for h in wa.hits]
    bits = uint_array(bits_np[br.line[sel]])
    Wk = _pick([_take(w, idx) for w in wa.W], kd)
    own = uint_array(cr.own_ref[sel].astype(np.uint32))
    # the owner's hit record b1 (a cylinder's part)
    part = np.where(cr.own_a, _host(wa.hits, "b1")[kk, cols], _host(wb.hits, "b1")[kk, cols])
    if cfg.n_lights:
        part = np.where(cr.shadow, np.where(cr.own_a, _shadow_host(wa, "b1")[kk, light, cols],
                                            _shadow_host(wb, "b1")[kk, light, cols]), part)
    part = float_array(part[sel])
    is_shadow = t.Bool(uint_array(cr.shadow[sel].astype(np.uint32)) > 0)
    li = uint_array(light[sel])
    return _Kept(sel, br.line[sel], kd, idx, hits, bits, Wk, own, part, is_shadow, li)


def _ray_at_k(rays, c, kp):
    """Component c (0: origin, 1: direction) of each kept crossing's chain
    ray at its vertex k, from a _Walk's per-vertex rays."""
    return _pick([dr.gather(T().Array3f, r[c], kp.idx) for r in rays], kp.kd)


def _jump(scene, cfg, cr, kp):
    """Each kept crossing's jump W_k (L(r_k(a)) - L(r_k(b))): the Whitted
    tree from vertex k on either side (its expectation), 0 where not finite
    (Array3f, evaluated, detached)."""
    t = T()
    m = kp.m
    with dr.suspend_grad():
        o2 = _cat3(_ray_at_k(cr.wa.rays, 0, kp), _ray_at_k(cr.wb.rays, 0, kp))
        d2 = _cat3(_ray_at_k(cr.wa.rays, 1, kp), _ray_at_k(cr.wb.rays, 1, kp))
        Lr = radiance(scene, cfg.feats.replace(count_rays=False), o2, d2, min_weight=cfg.min_weight,
                      depth=t.UInt32(concat([t.Float(kp.kd), t.Float(kp.kd)])))
        i2 = dr.arange(t.UInt32, m)
        # (counts opaque: a literal would make a kernel per crossing count)
        jump = kp.Wk * (dr.gather(t.Array3f, Lr, i2) -
                        dr.gather(t.Array3f, Lr, i2 + dr.opaque(t.UInt32, m)))
        jump = dr.select(dr.isfinite(jump.x) & dr.isfinite(jump.y) & dr.isfinite(jump.z),
                         jump, 0.0)
        dr.eval(jump)
    return jump


def _edge_g(scene, cfg, kp, L, X, Y, lanes):
    """The candidate edge functions g at image positions (X, Y) for the kept
    crossings `lanes` (UInt32): the chain's k-th ray replayed through the
    recorded primitives (for a shadow boundary the ray from the replayed
    vertex point to the light)."""
    t = T()
    hh = [_take_hit(h, lanes) for h in kp.hits]
    kl = _take(kp.kd, lanes)
    lx, ly = L.lens_of(kp.line)
    lens = (None, None) if lx is None else (_take(lx, lanes), _take(ly, lanes))
    o, d, p = _replay(scene, cfg.f, X, Y, hh, _take(kp.bits, lanes), kl, lens)
    lp = dr.gather(t.Array3f, scene.light_p, _take(kp.li, lanes))
    sh = _take(kp.is_shadow, lanes)
    return _edge_functions(scene, _take(kp.own, lanes), _take(kp.part, lanes),
                           dr.select(sh, p, o), dr.select(sh, lp - p, d))


def _motion(scene, cfg, kp, L, br):
    """Each kept crossing's motion (_Motion): its edge function g and g's
    image gradient (g_x, g_y) from central differences of replays at
    x +- H_GRAD, the candidate that changes sign across the crossing
    (_pick_candidate), and the line's balance weight."""
    t = T()
    m = kp.m
    s_c = 0.5 * (br.sa[kp.sel] + br.sb[kp.sel])
    xc, yc = L.points(kp.line, s_c)
    with dr.suspend_grad():
        h = H_GRAD
        g4 = _edge_g(scene, cfg, kp, L, float_array(np.concatenate([xc + h, xc - h, xc, xc])),
                     float_array(np.concatenate([yc, yc, yc + h, yc - h])),
                     dr.arange(t.UInt32, 4 * m) % dr.opaque(t.UInt32, m))
        dr.eval(g4)
        g4 = np.stack([np.asarray(g.numpy(), np.float64).reshape(4, m) for g in g4])  # (C, 4, m)
    horiz = L.vert[kp.line] == 0
    pick = _pick_candidate(np.where(horiz, g4[:, 0], g4[:, 2]), np.where(horiz, g4[:, 1], g4[:, 3]))
    cols = np.arange(m)
    g4 = g4[np.maximum(pick, 0), :, cols].T                                      # (4, m)
    gx = (g4[0] - g4[1]) / (2 * h)
    gy = (g4[2] - g4[3]) / (2 * h)
    along = np.where(horiz, gx, gy)
    den = np.abs(gx) + np.abs(gy)
    fine = np.isfinite(den) & (den > 0) & np.isfinite(along) & (pick >= 0)
    wgt = np.where(fine, np.sign(along) / np.where(fine, den, 1.0), 0.0) / L.lines
    cand_g = _edge_g(scene, cfg, kp, L, float_array(xc), float_array(yc), dr.arange(t.UInt32, m))
    pk = uint_array(np.maximum(pick, 0))
    gc = dr.select(pk == 0, cand_g[0], dr.select(pk == 1, cand_g[1], cand_g[2]))
    move = -(gc - dr.detach(gc))
    move = dr.select(dr.isfinite(move), move, 0.0)
    return _Motion(move, wgt, int((~fine).sum()))


def _splat_term(jump, mo, kp, L, cfg, tile_inverse):
    """The per-crossing term jump * move * weight scatter-added into each
    line's pixel (Array3f per pixel, tile order with `tile_inverse`)."""
    term = jump * (mo.move * float_array(mo.wgt))
    pos = np.stack([L.px[kp.line] + 0.5, L.py[kp.line] + 0.5], 1)
    return splat(term, pos, cfg.W, cfg.H, tile_inverse)


def chain_edge_term(scene, feats, seed, lines=None, min_weight=None,
                    tile_inverse=None):
    """The term of the edges seen through specular chains (Array3f per
    pixel, tile order when `tile_inverse` is given), 0 in value; (None,
    None) when nothing applies, (None, stats) when crossings were found but
    none kept. Also returns a stats dict. lines: lines of
    each direction per pixel near an edge (default DEFAULT_LINES)."""
    cfg = _setup(scene, feats, seed, lines, min_weight)
    if cfg is None:
        return None, None
    hot = _pilot(scene, cfg)
    if hot is None:
        return None, None
    L = _Lines(cfg.W, np.flatnonzero(hot.ravel()), cfg.lines, cfg.rng)
    found = _search(scene, cfg, L)
    stats = {"chain_pixels": int(hot.sum()), "chain_lines": L.n,
             "chain_crossings": int(len(found.cand))}
    if len(found.cand) == 0:
        return None, None
    br = _refine(found, cfg.nb)
    cr = _classify(found, br, cfg)
    stats["chain_edges"] = int((cr.ok & ~cr.shadow).sum())
    stats["chain_shadow_edges"] = int((cr.ok & cr.shadow).sum())
    stats["chain_through_cylinder"] = cr.through_cylinder
    if cr.through_cylinder:
        gradients.warn_once(
            "chain through a cylinder",
            f"{cr.through_cylinder} edge crossings of this render are seen through a specular "
            f"chain that passes a cylinder (a mirror or glass cylinder) or are shadows a "
            f"cylinder receives there: their part of the derivative is not computed (the "
            f"cylinder's hit does not follow a moving ray), so the derivative misses it; "
            f"stats['edges']['chain_through_cylinder'] counts them (docs/derivatives.md, "
            f"'What is differentiable')")
    if not cr.ok.any():
        return None, stats                 # (stats: what was found and left out)
    kp = _kept(cr, br, found.bits, cfg)
    jump = _jump(scene, cfg, cr, kp)
    mo = _motion(scene, cfg, kp, L, br)
    stats["chain_dropped"] = mo.dropped
    out = _splat_term(jump, mo, kp, L, cfg, tile_inverse)
    stats["chain_samples"] = kp.m
    return out, stats
