"""Per-hit work shared by every integrator: local shading at a hit and the
reflected and refracted children's directions and weights (SCENE_FORMAT.md,
"Shading"), and the trace -> surface interaction -> shade step that every
integrator's loop repeats (:func:`trace_and_shade`). Keeping it in one place
means the ray-tree loop and any other loop over the same tree can never
disagree, and speed work on the step changes one function."""
import math

import drjit as dr

from ..accel.traverse import any_hit, closest_hit
from ..geometry.interaction import surface_interaction
from ..geometry.offset import spawn_origin, spawn_to
from ..types import T


class Material:
    """Material values of each lane's hit, gathered by material id (= shape id)."""

    def __init__(self, scene, features, mat_id, active):
        t = T()
        g = lambda k: dr.gather(t.Float, scene.mat[k], mat_id, active)
        self.ka, self.kd, self.ks = g("ka"), g("kd"), g("ks")
        self.exponent = g("specularexponent")
        self.diffuse = dr.gather(t.Array3f, scene.mat["diffusecolor"], mat_id, active)
        self.texture = t.Int32(g("texture")) if features.textures else None
        self.specular = dr.gather(t.Array3f, scene.mat["specularcolor"], mat_id, active)
        self.reflectivity = g("reflectivity")
        self.eta = g("refractiveindex")
        n = dr.width(mat_id)
        glass = features.glass or features.refraction
        mirrors = features.mirrors or features.reflection
        self.refractive = (g("isrefractive") > 0.5) if glass else dr.zeros(t.Bool, n)
        self.reflective = ((g("isreflective") > 0.5) & ~self.refractive) if mirrors \
            else dr.zeros(t.Bool, n)


def texture_color(scene, tex_id, uv, base, active):
    """Diffuse colour where a texture is bound: each lane reads its own texture
    at (u, v); v = 0 is the bottom row of the image (OBJ/PLY convention)."""
    t = T()
    pos = t.Array2f(uv.x, 1.0 - uv.y)
    out = base
    for k, tex in enumerate(scene.textures):
        m = active & (tex_id == k)
        c = tex.eval(pos, active=m)
        out = dr.select(m, t.Array3f(c[0], c[1], c[2]), out)
    return out


def fresnel_dielectric(cos_i, eta):
    """Unpolarised Fresnel reflectance of a smooth dielectric interface.

    cos_i : cosine of the incident angle (>= 0); eta : eta_t / eta_i.
    Returns (F, cos_t): F = 1 under total internal reflection (cos_t = 0 there).
    """
    sin2_t = (1.0 - cos_i * cos_i) / (eta * eta)
    tir = sin2_t >= 1.0
    cos_t = dr.sqrt(dr.maximum(0.0, 1.0 - sin2_t))
    rs = (cos_i - eta * cos_t) / (cos_i + eta * cos_t)
    rp = (eta * cos_i - cos_t) / (eta * cos_i + cos_t)
    F = 0.5 * (rs * rs + rp * rp)
    return dr.select(tir, 1.0, F), dr.select(tir, 0.0, cos_t)


def phong_power(x, e):
    """x^e for x in [0, 1], e >= 0, 0 where the result underflows.

    Dr.Jit 1.5's dr.power returns -inf (not 0) for some results just below
    the smallest normal float: 0.0288^200 in float64 gave -inf, and one such
    Blinn-Phong lobe made a showcase pixel NaN at 16384 spp (found by the
    accuracy study's reference). Results below the smallest normal are
    invisible, so they are 0 here. x^0 is 1, also for x = 0 (dr.power with a
    per-lane exponent gave NaN for 0^0: it computes exp2(e log2 x))."""
    smallest_normal_log2 = -1022.0 if T().double else -126.0
    p = dr.select(e * dr.log2(x) < smallest_normal_log2, 0.0, dr.power(x, e))
    return dr.select(e == 0, 1.0, p)


def reflect(d, n):
    """Mirror direction of d about n."""
    return d - 2.0 * dr.dot(d, n) * n


def refract(d, n, eta, cos_i, cos_t):
    """Refracted direction of unit d through the interface with normal n facing
    against d, eta = eta_t / eta_i (cos_t from fresnel_dielectric)."""
    return dr.normalize(d / eta + (cos_i / eta - cos_t) * n)


def _one_light(scene, features, li, p, p_err, ng, nf, v, kd_cd, ks_cs, exponent, active,
               occluded=None):
    """Diffuse and specular terms of light `li` (UInt32 per lane), with its
    shadow ray (from p, error box p_err, geometric normal ng; nf is the
    shading normal facing the viewer); `occluded` (a Bool per lane) instead
    of the shadow ray says whether the light is hidden."""
    t = T()
    lp = dr.gather(t.Array3f, scene.light_p, li, active)
    I = dr.gather(t.Array3f, scene.light_i, li, active)
    to_l = lp - p
    dist = dr.norm(to_l)
    l = to_l / dist
    ndl = dr.dot(nf, l)
    # n.l is known only to within the hit point's error over the distance: a
    # light that close to the tangent plane (a light on the surface itself)
    # is in the plane, n.l = 0, not lit; otherwise the sign of a rounding
    # error would switch the specular lobe on and off (issue 9, "a light
    # exactly on a surface").
    lit = active & (ndl * dist > dr.dot(dr.abs(nf), p_err))
    traced = t.UInt32(lit)                   # shadow rays traced (1 or 0)
    if occluded is None:
        o_s, d_s, t_s = spawn_to(p, p_err, ng, lp)
        lit &= ~any_hit(scene, features, o_s, d_s, t_s, lit)
    else:
        lit &= ~occluded
    if features.mode == "physical":
        D = I * kd_cd * (ndl / (dist * dist * math.pi))
    else:
        D = I * kd_cd * ndl
    if features.specular and features.mode != "physical":
        h = dr.normalize(l + v)
        S = I * ks_cs * phong_power(dr.maximum(dr.dot(nf, h), 0.0), exponent)
    else:
        S = dr.zeros(t.Array3f, dr.width(p))
    return dr.select(lit, D, 0.0), dr.select(lit, S, 0.0), traced


@dr.syntax
def _light_sum(scene, features, p, p_err, ng, nf, v, kd_cd, ks_cs, exponent, active):
    """Sum over point lights of the diffuse and specular terms, with shadow
    rays. Returns (D, S, number of shadow rays traced)."""
    t = T()
    n = dr.width(p)
    D = dr.zeros(t.Array3f, n)               # diffuse sum
    S = dr.zeros(t.Array3f, n)               # specular (Blinn-Phong) sum
    li = dr.zeros(t.UInt32, n)               # light index
    ns = dr.zeros(t.UInt32, n)               # shadow rays traced
    # Only lanes with something to light loop: a packet whose lanes all miss
    # (background) or need no local shading then skips the lights' set-up
    # and shading code instead of running it masked, once per light. Same
    # image; 640x480 16 spp, paired: showcase 0.95x, glass 0.94x, dragon
    # 0.98x the time (Zen 5 EPYC).
    live = t.Bool(active) & (li < scene.n_lights)
    hit = (p, p_err, ng, nf, v, kd_cd, ks_cs, exponent, active)
    if dr.hint(dr.grad_enabled(hit), mode="scalar"):
        # (the hit's values as loop state: Dr.Jit 1.5 drops the forward-mode
        # derivatives of values a loop reads from outside its state)
        while dr.hint(live, label="tracer_lights", max_iterations=-1):
            D, S, ns, li, live = _next_light(scene, features, hit, D, S, ns, li)
    else:
        # Without derivatives they stay out of the state: as read-only loop
        # state, Dr.Jit 1.5 finds them loop-invariant after tracing the body
        # and traces it (and its shadow rays' traversal) a second time.
        while dr.hint(live, label="tracer_lights", max_iterations=-1, exclude=[hit]):
            D, S, ns, li, live = _next_light(scene, features, hit, D, S, ns, li)
    return D, S, ns


def _next_light(scene, features, hit, D, S, ns, li):
    """One iteration of _light_sum's loop: light `li` added."""
    dl, sl, traced = _one_light(scene, features, li, *hit)
    return D + dl, S + sl, ns + traced, li + 1, li + 1 < scene.n_lights


def _local_shows(scene, features, mat):
    """Lanes whose direct lighting can show in the Whitted tree's image: no
    shadow rays for the others (the tree's local shading there is weighted
    by 0, so the image is the same bit for bit). Glass in physical mode
    shows only its children; a mirror of reflectivity 1 shows (1 - r) * local
    = 0; kd = 0 with no specular lobe lights nothing. The last two only where
    those values carry no gradient (a forward derivative w.r.t. them needs
    the lighting they multiply)."""
    t = T()
    shows = t.Bool(True)
    if (features.glass or features.refraction) and features.mode == "physical":
        shows &= ~mat.refractive
    if (features.mirrors or features.reflection) and not dr.grad_enabled(scene.mat["reflectivity"]):
        shows &= ~(mat.reflective & (mat.reflectivity >= 1.0))
    if not (dr.grad_enabled(scene.mat["kd"]) or dr.grad_enabled(scene.mat["ks"])):
        lobe = (mat.ks > 0) if features.specular and features.mode != "physical" else t.Bool(False)
        shows &= (mat.kd > 0) | lobe
    return shows


class HitShading:
    """Result of shade_hit. contrib : radiance added at this hit (before the
    ray's weight); kr/kt : weights of the reflected/refracted child (0 where
    none); o_r, d_r, o_t, d_t : their origins and directions; n_shadow :
    UInt32, the shadow rays traced."""


def shade_hit(scene, features, si, d, active, light=None, occluded=None):
    """Local shading and children of the hits `si` of rays with direction `d`.

    light : None sums every point light (the Whitted tree); a UInt32 light
    index per lane evaluates that one light only, weighted by the number of
    lights (the single-path estimator picks it uniformly at random, which
    keeps its loop free of a nested differentiable loop).
    occluded : with `light`, a Bool per lane that says whether that light is
    hidden, instead of its shadow ray (tracer.diff.shadow_edges shades both sides
    of a shadow boundary at one point)."""
    t = T()
    n = dr.width(d)
    mat = Material(scene, features, dr.maximum(si.shape, 0), active)
    front = dr.dot(d, si.n) < 0
    nf = dr.select(front, si.n, -si.n)       # geometric normal facing the incoming ray
    if features.shading_normals:             # shading normal on the same side
        ns = dr.select(dr.dot(si.ns, nf) < 0, -si.ns, si.ns)
    else:
        ns = nf
    v = -d
    cd = mat.diffuse
    if features.textures:
        cd = texture_color(scene, mat.texture, si.uv, cd, active)
    res = HitShading()
    if features.mode == "physical":
        ambient = dr.zeros(t.Array3f, n)
    else:
        ambient = mat.ka * cd
    if features.shadows and light is None:
        lights_on = active & _local_shows(scene, features, mat)
        D, S, res.n_shadow = _light_sum(scene, features, si.p, si.p_err, si.n, ns, v,
                                        mat.kd * cd, mat.ks * mat.specular, mat.exponent,
                                        lights_on)
    elif features.shadows:
        D, S, res.n_shadow = _one_light(scene, features, light, si.p, si.p_err, si.n, ns, v,
                                        mat.kd * cd, mat.ks * mat.specular, mat.exponent,
                                        active & (scene.n_lights > 0), occluded)
        D, S = D * scene.n_lights, S * scene.n_lights
    else:
        D = S = dr.zeros(t.Array3f, n)
        res.n_shadow = dr.zeros(t.UInt32, n)
    local = ambient + D + S
    zero = dr.zeros(t.Float, n)
    res.kr = zero
    res.kt = zero
    res.o_r = res.o_t = si.p
    res.d_r = res.d_t = d
    contrib = local
    # Weighting of the local shading (also at the depth limit, where no child
    # is traced: features.mirrors / glass), then the children's rays
    # (features.reflection / refraction, only below nbounces > 0).
    if features.mirrors or features.reflection:
        r = dr.select(mat.reflective, mat.reflectivity, 0.0)
        contrib = dr.select(mat.reflective, (1.0 - r) * local, contrib)
        if features.reflection:
            res.kr = r
    if features.glass or features.refraction:
        contrib = dr.select(mat.refractive, S if features.mode != "physical" else zero, contrib)
    if features.reflection or features.refraction:
        res.d_r = reflect(d, ns)
        res.o_r = spawn_origin(si.p, si.p_err, si.n, res.d_r)
    if features.refraction:
        # Geometric orientation: entering when the ray meets the outward normal.
        eta = dr.select(front, mat.eta, dr.rcp(mat.eta))      # eta_t / eta_i
        cos_i = dr.maximum(dr.dot(v, ns), 0.0)
        F, cos_t = fresnel_dielectric(cos_i, eta)
        refr = mat.refractive
        res.kr = dr.select(refr, F, res.kr)
        kt = 1.0 - F
        if features.mode == "physical":
            # Radiance is compressed into a smaller solid angle on entering a
            # denser medium: Mitsuba's dielectric scales it by (eta_i/eta_t)^2.
            kt = kt / (eta * eta)
        res.kt = dr.select(refr, kt, 0.0)
        res.d_t = refract(d, ns, eta, cos_i, cos_t)
        res.o_t = spawn_origin(si.p, si.p_err, si.n, res.d_t)
    res.contrib = contrib
    return res


def trace(scene, features, o, d, active=True, moving=False):
    """Closest hit of rays (o, d) and its surface record: (hit : PrelimHit,
    si : SurfaceInteraction). moving : see surface_interaction."""
    hit = closest_hit(scene, features, o, d, active=active)
    return hit, surface_interaction(scene, features, o, d, hit, moving=moving)


def trace_and_shade(scene, features, o, d, active=True, moving=False, light=None):
    """One step of every integrator: trace rays (o, d), describe their hits
    and shade them. Returns (hit : PrelimHit, si : SurfaceInteraction,
    sh : HitShading); sh holds values only on active lanes that hit
    something. moving : see surface_interaction; light : see shade_hit."""
    hit, si = trace(scene, features, o, d, active, moving)
    sh = shade_hit(scene, features, si, d, active & hit.valid, light=light)
    return hit, si, sh
