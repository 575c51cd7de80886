"""Hard cases for the renderer's numerics: scenes that break float32 ray tracing.

    .venv/bin/python examples/hard_cases.py [--width 160] [--height 120] [--out out/hard]

Each case is a scene dict (and the scene its image must equal). Every case is
rendered in float32 and in float64; the table gives, for each, the share of
pixels whose largest per-channel absolute difference from the float64 image of
the reference scene is at most 2e-3. For a scaled or translated scene the
reference is the untransformed scene (SCENE_FORMAT.md, "Validation and
invariance": the picture must not change). The same library is imported by
tests/test_hard_cases.py, which adds closed-form answers where they exist
(:func:`analytic_image` and the Fresnel helpers).
"""
import argparse
import copy
import json
import math
import os
import sys

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

COURSEWORK = os.path.normpath(os.path.join(ROOT, "..", "shared", "real-assets", "coursework-scenes"))
SCENES = os.path.join(ROOT, "scenes")
ATOL = 2e-3                      # largest per-channel difference that counts as "the same pixel"
FAR_TRANSLATION = (1e5, -3e4, 2e5)
DEFAULT_KA = 0.1                 # SCENE_FORMAT.md: ambient coefficient when "ka" is absent


# --- scene building blocks ----------------------------------------------------

def mat(color=(0.8, 0.5, 0.5), **kw):
    """A complete coursework material (every key present), with overrides."""
    m = {"ks": 0.1, "kd": 0.9, "specularexponent": 20, "diffusecolor": list(color),
         "specularcolor": [1.0, 1.0, 1.0], "isreflective": False, "reflectivity": 1.0,
         "isrefractive": False, "refractiveindex": 1.0}
    m.update(kw)
    return m


def glass(eta=1.5, ks=0.0, **kw):
    return mat((1.0, 1.0, 1.0), ks=ks, kd=0.0, isrefractive=True, refractiveindex=eta, **kw)


def mirror(r=1.0, **kw):
    return mat((0.9, 0.9, 0.9), isreflective=True, reflectivity=r, **kw)


def sphere(center, radius, material=None):
    return {"type": "sphere", "center": list(center), "radius": radius,
            "material": material or mat()}


def quad(v0, v1, v2, v3, material=None):
    return {"type": "plane", "v0": list(v0), "v1": list(v1), "v2": list(v2), "v3": list(v3),
            "material": material or mat((0.6, 0.7, 0.6))}


def triangle(v0, v1, v2, material=None):
    return {"type": "triangle", "v0": list(v0), "v1": list(v1), "v2": list(v2),
            "material": material or mat((0.6, 0.6, 0.8))}


def floor_quad(y=0.0, half=5.0, z0=None, z1=None, material=None):
    """Square quad in the plane y, facing +y (counter-clockwise seen from above)."""
    z0 = -half if z0 is None else z0
    z1 = half if z1 is None else z1
    return quad((-half, y, z0), (-half, y, z1), (half, y, z1), (half, y, z0), material)


def light(position, intensity=(1.0, 1.0, 1.0)):
    return {"type": "pointlight", "position": list(position), "intensity": list(intensity)}


def scene(shapes, lights, position=(0, 0, -3), look_at=(0, 0, 0), up=(0, 1, 0), fov=40.0,
          width=160, height=120, mode="phong", nbounces=8, background=(0.0, 0.0, 0.0)):
    """A complete scene dict (the coursework format)."""
    return {"nbounces": nbounces, "rendermode": mode,
            "camera": {"type": "pinhole", "width": width, "height": height,
                       "position": list(position), "lookAt": list(look_at),
                       "upVector": list(up), "fov": fov, "exposure": 1.0},
            "scene": {"backgroundcolor": list(background), "lightsources": lights,
                      "shapes": shapes}}


def sized(data, width, height):
    """A copy of `data` rendered at width x height."""
    out = copy.deepcopy(data)
    out["camera"]["width"], out["camera"]["height"] = int(width), int(height)
    return out


# --- transforms -----------------------------------------------------------------

def transform_scene(data, scale=1.0, translate=(0.0, 0.0, 0.0)):
    """Copy of a decoded scene dict with every position and length scaled by
    `scale`, then translated by `translate`.

    Moves camera position and lookAt, light positions, sphere centre and radius,
    cylinder centre, radius and half height, triangle and plane vertices, a
    trianglemesh's "transform" (its scale is multiplied by `scale`, its
    translation scaled and offset) and a thin lens' aperture and focus
    distance. In "physical" mode light intensities are multiplied by scale**2
    (radiance falls off as 1/d**2); phong and binary modes have no falloff.
    Directions (up vector, cylinder axis) and angles (fov) are unchanged.
    """
    s = float(scale)
    off = np.asarray(translate, dtype=np.float64)
    out = copy.deepcopy(data)

    def point(p):
        return (np.asarray(p, dtype=np.float64) * s + off).tolist()

    cam = out["camera"]
    cam["position"], cam["lookAt"] = point(cam["position"]), point(cam["lookAt"])
    for k in ("aperture", "focusdistance"):
        if k in cam:
            cam[k] = cam[k] * s
    physical = out.get("rendermode") == "physical"
    for lt in out["scene"].get("lightsources", []):
        lt["position"] = point(lt["position"])
        if physical:
            lt["intensity"] = [x * s * s for x in lt["intensity"]]
    for sh in out["scene"]["shapes"]:
        typ = sh["type"]
        if typ in ("sphere", "cylinder"):
            sh["center"] = point(sh["center"])
            sh["radius"] = sh["radius"] * s
            if typ == "cylinder":
                sh["height"] = sh["height"] * s
        elif typ in ("triangle", "plane"):
            for k in ("v0", "v1", "v2", "v3"):
                if k in sh:
                    sh[k] = point(sh[k])
        elif typ == "trianglemesh":
            tr = sh.setdefault("transform", {})
            sc = tr.get("scale", 1.0)
            tr["scale"] = [x * s for x in sc] if isinstance(sc, list) else sc * s
            tr["translate"] = point(tr.get("translate", [0.0, 0.0, 0.0]))
        else:
            raise ValueError(f"transform_scene: unknown shape type {typ!r}")
    return out


# --- the case library -------------------------------------------------------------

def coursework(name, width=160, height=120, folder=COURSEWORK):
    """A coursework handout scene switched to "rendermode": "phong", at width x height."""
    with open(os.path.join(folder, name)) as f:
        data = json.load(f)
    data["rendermode"] = "phong"
    return sized(data, width, height)


def showcase(width=160, height=120):
    """scenes/showcase.json with one sample at each pixel centre (its "sampling"
    block removed: invariance is a property of each ray, supersampling only
    blurs it). Load with scene_dir=SCENES (its meshes are relative paths)."""
    with open(os.path.join(SCENES, "showcase.json")) as f:
        data = json.load(f)
    data.pop("sampling", None)
    return sized(data, width, height)


def smallpt_cornell(width=160, height=120):
    """smallpt's Cornell box: walls are spheres of radius 1e5 (their surfaces
    ~1e5 from their centres), a mirror and a glass ball, a point light inside
    the box (phong mode). The camera sits inside the box (smallpt moves its
    rays 140 units forward; the front wall would hide the box otherwise)."""
    wall = 1e5
    d = np.array([0.0, -0.042612, -1.0])
    pos = np.array([50.0, 52.0, 295.6]) + 140.0 * d / np.linalg.norm(d)
    shapes = [
        sphere((wall + 1, 40.8, 81.6), wall, mat((0.75, 0.25, 0.25))),      # left
        sphere((-wall + 99, 40.8, 81.6), wall, mat((0.25, 0.25, 0.75))),    # right
        sphere((50, 40.8, wall), wall, mat((0.75, 0.75, 0.75))),            # back
        sphere((50, 40.8, -wall + 170), wall, mat((0.1, 0.1, 0.1))),        # front
        sphere((50, wall, 81.6), wall, mat((0.75, 0.75, 0.75))),            # bottom
        sphere((50, -wall + 81.6, 81.6), wall, mat((0.75, 0.75, 0.75))),    # top
        sphere((27, 16.5, 47), 16.5, mirror(0.9)),
        sphere((73, 16.5, 78), 16.5, glass(1.5, ks=0.3)),
    ]
    return scene(shapes, [light((50, 70, 81.6), (0.9, 0.9, 0.9))], position=pos.tolist(),
                 look_at=(pos + d).tolist(), fov=2 * math.degrees(math.atan(0.5135)),
                 width=width, height=height, background=(0.0, 0.0, 0.0))


def tiny_spheres(width=160, height=120):
    """Spheres of radius 1e-3 and 2e-3 at the origin on a floor, seen from
    ~0.01 away; translate it 1e3..1e4 from the origin (:func:`transform_scene`)."""
    shapes = [sphere((0, 0, 0), 1e-3, mat((0.8, 0.4, 0.3), ks=0.4)),
              sphere((3.2e-3, 1e-3, 1.5e-3), 2e-3, mat((0.3, 0.5, 0.8), ks=0.4)),
              floor_quad(-1e-3, 0.05, material=mat((0.7, 0.7, 0.6)))]
    return scene(shapes, [light((-4e-3, 0.012, -8e-3), (0.9, 0.9, 0.9))],
                 position=(0.003, 0.004, -0.01), look_at=(1.2e-3, 0, 0.5e-3), fov=45,
                 width=width, height=height, background=(0.1, 0.1, 0.15))


def big_floor_sphere(width=160, height=120, radius=1e4):
    """A sphere of radius `radius` as the floor under a unit ball, lit from above."""
    shapes = [sphere((0, -radius, 0), radius, mat((0.6, 0.7, 0.6))),
              sphere((0, 1, 0), 1.0, mat((0.8, 0.4, 0.3), ks=0.3))]
    return scene(shapes, [light((3, 6, -4))], position=(0, 1.5, -6), look_at=(0, 0.6, 0),
                 fov=50, width=width, height=height, background=(0.2, 0.2, 0.3))


def one_sphere(width=160, height=120, **material):
    """One unit sphere at the origin under one light: the closed-form case."""
    return scene([sphere((0, 0, 0), 1.0, mat((0.8, 0.5, 0.4), **material))],
                 [light((2, 2.5, -3))], position=(0, 0, -3.5), look_at=(0, 0, 0), fov=40,
                 width=width, height=height, background=(0.05, 0.05, 0.05))


def inside_sphere(width=160, height=120, radius=2.0):
    """The camera at the centre of a diffuse sphere, a light inside it too."""
    return scene([sphere((0, 0, 0), radius, mat((0.7, 0.6, 0.5), ks=0.2))],
                 [light((0.3 * radius, 0.4 * radius, -0.2 * radius))],
                 position=(0, 0, 0), look_at=(0.2, 0.1, 1), fov=70,
                 width=width, height=height)


def inside_glass(width=160, height=120, eta=1.5, nbounces=8, ks=0.0, background=(1, 1, 1)):
    """The camera inside a glass sphere (r = 1), 0.9 from its centre, looking
    across it: rays meet the surface on both sides of the critical angle.
    With nbounces 1 and ks 0 a pixel is exactly 1 - F (:func:`inside_glass_expected`)."""
    return scene([sphere((0, 0, 0), 1.0, glass(eta, ks=ks))], [light((0, 3, 0))],
                 position=(0.9, 0, 0), look_at=(0.9, 0, 1), fov=100, nbounces=nbounces,
                 width=width, height=height, background=background)


def silhouette(width=160, height=120):
    """A narrow view (fov 0.5 degrees) centred on a unit sphere's silhouette:
    most rays graze the sphere or just miss it."""
    cam = np.array([0.0, 0.0, -10.0])
    a = math.asin(1 / 10.0)                     # half angle of the tangent cone
    target = cam + math.sqrt(99.0) * np.array([math.sin(a), 0.0, math.cos(a)])
    return scene([sphere((0, 0, 0), 1.0, mat((0.8, 0.5, 0.4), ks=0.3))], [light((3, 4, -8))],
                 position=cam.tolist(), look_at=target.tolist(), fov=0.5,
                 width=width, height=height, background=(0.1, 0.1, 0.3))


def parallel_quad(width=160, height=121, with_quad=True):
    """The camera in the plane y = 0 of a quad in front of it: every ray of the
    middle row (odd height) runs inside the quad's plane. The quad must be
    invisible; the light is in the plane too, so it casts no shadow either."""
    shapes = [sphere((0, 0, 5), 1.0, mat((0.8, 0.5, 0.4))),
              sphere((1.5, 0.6, 6), 0.7, mat((0.4, 0.7, 0.5)))]
    if with_quad:
        shapes.append(floor_quad(0.0, 1.0, z0=1.0, z1=3.0, material=mat((0.9, 0.9, 0.2))))
    return scene(shapes, [light((0, 0, -6))], position=(0, 0, -3), look_at=(0, 0, 5),
                 fov=40, width=width, height=height, background=(0.1, 0.1, 0.2))


def camera_on_plane(width=160, height=121, with_plane=True):
    """The camera exactly on a floor quad, looking along it: primary rays start
    on the plane and must not hit it at t = 0. Spheres above and below; the
    light is in the plane (so the plane shadows nothing)."""
    shapes = [sphere((0, 1.2, 2), 0.8, mat((0.8, 0.5, 0.4))),
              sphere((0.5, -1.2, 2.5), 0.8, mat((0.4, 0.5, 0.8)))]
    if with_plane:
        shapes.append(floor_quad(0.0, 5.0, material=mat((0.9, 0.9, 0.2))))
    return scene(shapes, [light((0, 0, -8))], position=(0, 0, -3), look_at=(0, 0, 0),
                 fov=60, width=width, height=height, background=(0.1, 0.1, 0.2))


def sphere_on_plane(width=160, height=120):
    """A unit ball resting on a floor quad (touching at the origin), seen close
    to the contact; the light is high and to the side."""
    shapes = [sphere((0, 1, 0), 1.0, mat((0.8, 0.5, 0.4))),
              floor_quad(0.0, 6.0, material=mat((0.7, 0.7, 0.7)))]
    return scene(shapes, [light((2.5, 5, -1.5))], position=(0.4, 0.35, -2.2),
                 look_at=(0.2, 0.0, 0.0), fov=40, width=width, height=height,
                 background=(0.1, 0.1, 0.2))


def light_on_surface(width=160, height=120):
    """A light lying exactly on a floor quad, lighting a ball above it."""
    shapes = [sphere((0.3, 1.2, 1.0), 0.6, mat((0.8, 0.5, 0.4))),
              floor_quad(0.0, 5.0, material=mat((0.7, 0.7, 0.7)))]
    return scene(shapes, [light((0, 0, 0.5))], position=(0, 1.5, -3), look_at=(0, 0.6, 1),
                 fov=50, width=width, height=height, background=(0.1, 0.1, 0.2))


def light_inside_sphere(width=160, height=120):
    """The only light is inside a closed sphere: outside, everything shows
    only its ambient term."""
    shapes = [sphere((0, 1, 0), 1.0, mat((0.8, 0.5, 0.4))),
              floor_quad(0.0, 5.0, material=mat((0.7, 0.7, 0.7)))]
    return scene(shapes, [light((0.2, 1.1, -0.1))], position=(0, 2, -4), look_at=(0, 0.7, 0),
                 fov=50, width=width, height=height, background=(0.1, 0.1, 0.2))


def light_at_hit_point(width=160, height=120):
    """A light placed exactly where the primary ray of the centre pixel hits a
    floor quad (l = p - p = 0 there), with a ball it lights."""
    data = scene([sphere((0.6, 0.5, 0.8), 0.5, mat((0.8, 0.5, 0.4))),
                  floor_quad(0.0, 5.0, material=mat((0.7, 0.7, 0.7)))], [],
                 position=(0, 1.5, -2), look_at=(0, 0, 0.5), fov=50, width=width,
                 height=height, background=(0.1, 0.1, 0.2))
    o, d = camera_rays(data)
    k = (height // 2) * width + width // 2
    th = -o[k, 1] / d[k, 1]
    data["scene"]["lightsources"] = [light((o[k] + th * d[k]).tolist())]
    return data


def eta_one(width=160, height=120, with_glass=True):
    """A glass ball of refractive index exactly 1 (F = 0, no bending, ks = 0)
    in front of a coloured wall; the light is between ball and wall, so the
    ball casts no shadow that is seen. Must equal the wall alone."""
    cols = [(0.9, 0.2, 0.2), (0.2, 0.9, 0.2), (0.2, 0.2, 0.9), (0.9, 0.9, 0.2)]
    shapes = []
    for i, (x0, y0) in enumerate(((-2, -2), (0, -2), (-2, 0), (0, 0))):
        shapes.append(quad((x0, y0, 4), (x0, y0 + 2, 4), (x0 + 2, y0 + 2, 4), (x0 + 2, y0, 4),
                           mat(cols[i])))
    if with_glass:
        shapes.append(sphere((0.2, 0.1, 0), 0.8, glass(1.0)))
    return scene(shapes, [light((0, 0.5, 3))], position=(0, 0, -3), look_at=(0, 0, 0),
                 fov=45, width=width, height=height, background=(0.0, 0.0, 0.0))


def eta_sphere(width=160, height=120, eta=100.0):
    """A glass ball of index `eta` before a white background, nbounces 1,
    ks 0: a pixel on the ball is exactly F (:func:`eta_sphere_expected`)."""
    return scene([sphere((0, 0, 0), 1.0, glass(eta))], [light((2, 2, -3))],
                 position=(0, 0, -3.5), look_at=(0, 0, 0), fov=40, nbounces=1,
                 width=width, height=height, background=(1.0, 1.0, 1.0))


def facing_mirrors(width=160, height=120, nbounces=64):
    """Two parallel mirror quads facing each other, the camera between them
    looking into one at a slant: a corridor of 64 reflections."""
    m = mirror(0.93, ks=0.2, kd=0.5)
    shapes = [quad((-3, -2, 2), (-3, 2, 2), (3, 2, 2), (3, -2, 2), m),       # at z = 2
              quad((-3, -2, -2), (3, -2, -2), (3, 2, -2), (-3, 2, -2), m),    # at z = -2
              sphere((0.5, 0, 0), 0.3, mat((0.8, 0.4, 0.3))),
              floor_quad(-1.0, 3.0, z0=-2.0, z1=2.0, material=mat((0.5, 0.6, 0.5)))]
    return scene(shapes, [light((0, 1.5, 0))], position=(-1.5, 0.2, -1.0),
                 look_at=(0.6, -0.1, 2.0), fov=60, nbounces=nbounces,
                 width=width, height=height, background=(0.1, 0.1, 0.2))


def up_near_view(width=160, height=120, sine=1e-5):
    """The up vector `sine` radians from the view direction. Its component
    across the view is (0, 1, 0), so the picture must be that of up = (0, 1, 0)
    (:func:`one_sphere`)."""
    data = one_sphere(width, height)
    f = np.subtract(data["camera"]["lookAt"], data["camera"]["position"])
    f /= np.linalg.norm(f)
    perp = np.array([0.0, 1.0, 0.0]) - f[1] * f
    perp /= np.linalg.norm(perp)
    data["camera"]["upVector"] = (math.cos(sine) * f + math.sin(sine) * perp).tolist()
    return data


def narrow_fov(width=160, height=120, fov=1e-3):
    """fov 1e-3 degrees aimed at a unit sphere's silhouette from 3 away."""
    a = math.asin(1 / 3.0)
    look = (3 * math.sin(a) * math.cos(a), 0.0, -3 + 3 * math.cos(a) ** 2)
    return scene([sphere((0, 0, 0), 1.0, mat((0.8, 0.5, 0.4), ks=0.3))], [light((2, 3, -4))],
                 position=(0, 0, -3), look_at=look, fov=fov, width=width, height=height,
                 background=(0.1, 0.1, 0.3))


def wide_fov(width=160, height=120, fov=179.0):
    """fov 179 degrees over a floor and three balls."""
    shapes = [sphere((0, 0.5, 2), 0.5, mat((0.8, 0.5, 0.4))),
              sphere((-1.5, 0.5, 1), 0.5, mat((0.4, 0.8, 0.5))),
              sphere((1.2, 0.7, 0.3), 0.7, mat((0.4, 0.5, 0.8))),
              floor_quad(0.0, 50.0, material=mat((0.7, 0.7, 0.7)))]
    return scene(shapes, [light((0, 4, 0))], position=(0, 1, -1), look_at=(0, 0.8, 1),
                 fov=fov, width=width, height=height, background=(0.1, 0.1, 0.3))


def cases(width=160, height=120):
    """The image cases of the table: name -> (scene dict, reference dict,
    scene_dir, closed form). The reference dict is rendered in float64; the
    closed form, where one exists, is a function of the scene dict giving the
    exact (H, W, 3) image. Cases needing the coursework assets are left out
    when they are absent."""
    out = {}

    def invariance(name, data, scene_dir=None):
        out[name] = (data, data, scene_dir, None)
        out[f"{name} x1e-4"] = (transform_scene(data, 1e-4), data, scene_dir, None)
        out[f"{name} x1e4"] = (transform_scene(data, 1e4), data, scene_dir, None)
        out[f"{name} +(1e5,-3e4,2e5)"] = (transform_scene(data, 1.0, FAR_TRANSLATION), data,
                                          scene_dir, None)

    def grey(fn):
        return lambda data: np.repeat(fn(data)[..., None], 3, axis=2)

    for n in ("scene.json", "simple_phong.json", "mirror_image.json"):
        if os.path.exists(os.path.join(COURSEWORK, n)):
            invariance(n, coursework(n, width, height))
    invariance("showcase.json", showcase(width, height), SCENES)
    w, h = width, height
    out["smallpt r=1e5 walls"] = (smallpt_cornell(w, h),) * 2 + (None, None)
    tiny = tiny_spheres(w, h)
    out["tiny spheres +2e3"] = (transform_scene(tiny, 1, (1e3, 1.5e3, 1e3)), tiny, None, None)
    out["tiny spheres +1e4"] = (transform_scene(tiny, 1, (6e3, -4e3, 7e3)), tiny, None, None)
    for name, data, exact in (
            ("floor sphere r=1e4", big_floor_sphere(w, h), analytic_image),
            ("camera in sphere", inside_sphere(w, h), analytic_image),
            ("camera in glass (TIR)", inside_glass(w, h), None),
            ("critical angle nb=1", inside_glass(w, h, nbounces=1), grey(inside_glass_expected)),
            ("grazing silhouette", silhouette(w, h), analytic_image),
            ("sphere on plane", sphere_on_plane(w, h), analytic_image),
            ("light on surface", light_on_surface(w, h), analytic_image),
            ("light inside sphere", light_inside_sphere(w, h), analytic_image),
            ("light at hit point", light_at_hit_point(w, h), analytic_image),
            ("eta 100", eta_sphere(w, h, 100.0), eta_sphere_expected),
            ("one sphere", one_sphere(w, h), analytic_image),
            ("specular exp 0", one_sphere(w, h, ks=0.5, specularexponent=0), analytic_image),
            ("specular exp 1e6", one_sphere(w, h, ks=0.5, specularexponent=1e6), analytic_image),
            ("mirrors nb=64", facing_mirrors(w, h), None),
            ("fov 1e-3", narrow_fov(w, h), analytic_image),
            ("fov 179", wide_fov(w, h), analytic_image)):
        out[name] = (data, data, None, exact)
    ho = h + 1 - h % 2                    # odd height: a row of rays in the plane
    out["parallel quad"] = (parallel_quad(w, ho), parallel_quad(w, ho, False), None,
                            analytic_image)
    out["camera on plane"] = (camera_on_plane(w, ho), camera_on_plane(w, ho, False), None,
                              analytic_image)
    out["eta = 1"] = (eta_one(w, h), eta_one(w, h, False), None, None)
    out["up 1e-5 from view"] = (up_near_view(w, h), one_sphere(w, h), None, None)
    return out


# --- rendering and the metric -------------------------------------------------------

# Robustness techniques `main(--off ...)` can switch off, to show what each buys.
TECHNIQUES = ("camera_relative", "precise_quadrics", "edge_fallback", "triangle_t_bound")
OFF = set()       # set by main() only; the tests always render with everything on


def load(data, scene_dir=None):
    import tracer
    return tracer.scene_from_dict(data, scene_dir=scene_dir,
                                  camera_relative="camera_relative" not in OFF)


def render_image(data, double, scene_dir=None, aov=None):
    """(H, W, 3) float32 image of `data` in float32 (double=False) or float64.

    The scene is loaded after switching (arrays belong to a variant) and the
    float32 default is restored afterwards, whatever happens. aov: render that
    primary-hit AOV (tracer.render_aov) instead of the image.
    """
    import tracer
    with tracer.variant(double=double):
        s = load(data, scene_dir)
        if aov is not None:
            return np.asarray(tracer.render_aov(s, aov))
        feats = s.features.replace(**{k: False for k in OFF if k != "camera_relative"})
        return np.array(tracer.render(s, features=feats).numpy())


def render_both(data, scene_dir=None, aov=None):
    """{"float32": image, "float64": image} of one scene dict."""
    return {"float32": render_image(data, False, scene_dir, aov),
            "float64": render_image(data, True, scene_dir, aov)}


def share_within(a, b, atol=ATOL):
    """Share of pixels whose largest per-channel |a - b| is <= atol (NaN counts as far)."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    assert a.shape == b.shape, (a.shape, b.shape)
    diff = np.abs(a - b)
    if diff.ndim == 3:
        diff = diff.max(axis=2)
    return float(np.mean(diff <= atol))


# --- closed forms ---------------------------------------------------------------------

def camera_rays(data):
    """float64 primary rays of SCENE_FORMAT.md's pinhole (pixel centres,
    row-major): o, d as (H*W, 3), d unit."""
    c = data["camera"]
    w, h = c["width"], c["height"]
    p = np.asarray(c["position"], dtype=np.float64)
    f = np.asarray(c["lookAt"], dtype=np.float64) - p
    f /= np.linalg.norm(f)
    r = np.cross(f, np.asarray(c["upVector"], dtype=np.float64))
    r /= np.linalg.norm(r)
    u = np.cross(r, f)
    th = math.tan(math.radians(c["fov"]) / 2)
    j, i = np.mgrid[0:h, 0:w]
    x = (2 * (i.ravel() + 0.5) / w - 1) * th * w / h
    y = (1 - 2 * (j.ravel() + 0.5) / h) * th
    d = f[None] + x[:, None] * r[None] + y[:, None] * u[None]
    d /= np.linalg.norm(d, axis=1)[:, None]
    return np.broadcast_to(p, d.shape).copy(), d


def _hit_sphere(o, d, c, r):
    """Both roots (t0 <= t1) of |o + t d - c| = r for unit d; nan where none."""
    oc = o - np.asarray(c, dtype=np.float64)
    b = np.sum(oc * d, axis=1)
    f = oc - b[:, None] * d                     # closest-approach offset (no cancellation)
    disc = r * r - np.sum(f * f, axis=1)
    sq = np.sqrt(np.where(disc >= 0, disc, np.nan))
    cc = np.sum(oc * oc, axis=1) - r * r
    q = -b - np.copysign(sq, b)
    t0, t1 = cc / q, q
    return np.minimum(t0, t1), np.maximum(t0, t1)


def _hit_triangle(o, d, v0, v1, v2):
    """t of the ray/triangle hit (Moller-Trumbore in float64); nan on a miss."""
    v0, v1, v2 = (np.asarray(v, dtype=np.float64) for v in (v0, v1, v2))
    e1, e2 = v1 - v0, v2 - v0
    pv = np.cross(d, e2)
    det = pv @ e1
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / det
        tv = o - v0
        u = np.sum(tv * pv, axis=1) * inv
        qv = np.cross(tv, e1)
        v = np.sum(qv * d, axis=1) * inv
        t = (qv @ e2) * inv
    ok = (u >= 0) & (v >= 0) & (u + v <= 1) & np.isfinite(t) & (det != 0)
    return np.where(ok, t, np.nan), np.cross(e1, e2) / np.linalg.norm(np.cross(e1, e2))


def _prims(data):
    """Spheres and triangles of a scene dict (sphere/triangle/plane only)."""
    out = []
    for sid, sh in enumerate(data["scene"]["shapes"]):
        if sh["type"] == "sphere":
            out.append(("sphere", sid, (sh["center"], float(sh["radius"]))))
        elif sh["type"] == "triangle":
            out.append(("tri", sid, (sh["v0"], sh["v1"], sh["v2"])))
        elif sh["type"] == "plane":
            out.append(("tri", sid, (sh["v0"], sh["v1"], sh["v2"])))
            out.append(("tri", sid, (sh["v0"], sh["v2"], sh["v3"])))
        else:
            raise ValueError(f"analytic_image: no closed form for {sh['type']}")
    return out


def _closest(prims, o, d, tmin, tmax, skip=None):
    """Nearest hit in (tmin, tmax): t, shape id, outward normal; float64."""
    n = len(o)
    best = np.full(n, np.inf)
    sid = np.full(n, -1)
    nrm = np.zeros((n, 3))
    for kind, s, geo in prims:
        if kind == "sphere":
            t0, t1 = _hit_sphere(o, d, *geo)
            cand = [t0, t1]
        else:
            th, fn = _hit_triangle(o, d, *geo)
            cand = [th]
        for th in cand:
            ok = np.isfinite(th) & (th > tmin) & (th < tmax) & (th < best)
            best = np.where(ok, th, best)
            sid = np.where(ok, s, sid)
            if kind == "sphere":
                p = o + th[:, None] * d
                nn = (p - np.asarray(geo[0])) / geo[1]
            else:
                nn = np.broadcast_to(fn, (n, 3))
            nrm = np.where(ok[:, None], nn, nrm)
    return best, sid, nrm


def analytic_image(data):
    """Closed-form phong image (H, W, 3) of a scene of spheres, triangles and
    quads with no mirror and no glass: ambient + Blinn-Phong over the point
    lights with exact shadows (the shadow segment stops 1e-5 short of the
    light, as the renderer's does; a hit closer than 1e-9 of the segment
    length to its start is the surface itself; a light in the plane of the
    surface, n·l = 0 up to rounding, does not light it), in float64."""
    shapes = data["scene"]["shapes"]
    for sh in shapes:
        m = sh["material"]
        assert not m["isreflective"] and not m["isrefractive"], "analytic_image: no mirrors/glass"
    prims = _prims(data)
    o, d = camera_rays(data)
    th, sid, n = _closest(prims, o, d, 0.0, np.inf)
    hit = sid >= 0
    bg = np.asarray(data["scene"]["backgroundcolor"], dtype=np.float64)
    img = np.broadcast_to(bg, o.shape).copy()
    p = o + np.where(hit, th, 0)[:, None] * d
    n = n * np.where(np.sum(n * d, axis=1) > 0, -1.0, 1.0)[:, None]   # facing the ray
    v = -d
    for s in np.unique(sid[hit]):
        m = shapes[s]["material"]
        k = sid == s
        cd = np.asarray(m["diffusecolor"], dtype=np.float64)
        cs = np.asarray(m["specularcolor"], dtype=np.float64)
        col = np.broadcast_to(m.get("ka", DEFAULT_KA) * cd, (k.sum(), 3)).copy()
        for lt in data["scene"]["lightsources"]:
            lp = np.asarray(lt["position"], dtype=np.float64)
            li = np.asarray(lt["intensity"], dtype=np.float64)
            tl = lp - p[k]
            dist = np.linalg.norm(tl, axis=1)
            with np.errstate(invalid="ignore", divide="ignore"):
                l = tl / dist[:, None]
                hv = l + v[k]
                hv /= np.linalg.norm(hv, axis=1)[:, None]
            ndl = np.sum(n[k] * l, axis=1)
            ts, _, _ = _closest(prims, p[k], np.nan_to_num(l), 1e-9 * dist, dist * (1 - 1e-5))
            # |n.l| <= 1e-9 is a light in the surface's own plane (n.l = 0 but for rounding)
            lit = (ndl > 1e-9) & ~np.isfinite(ts)
            ndh = np.maximum(np.sum(n[k] * hv, axis=1), 0.0)
            e = float(m["specularexponent"])
            spec = np.where(ndh > 0, ndh ** e, 1.0 if e == 0 else 0.0)
            term = li[None] * (m["kd"] * cd[None] * ndl[:, None] + m["ks"] * cs[None] * spec[:, None])
            col += np.where(lit[:, None], np.nan_to_num(term), 0.0)
        img[k] = col
    c = data["camera"]
    return img.reshape(c["height"], c["width"], 3)


def fresnel(cos_i, eta):
    """Exact unpolarised dielectric Fresnel reflectance for a ray arriving with
    cos_i = |cos| of incidence from a medium of index 1 into one of index eta
    (eta < 1: leaving glass of index 1/eta); 1 under total internal reflection."""
    cos_i = np.clip(np.asarray(cos_i, dtype=np.float64), 0.0, 1.0)
    sin2_t = (1 - cos_i ** 2) / eta ** 2
    tir = sin2_t >= 1
    cos_t = np.sqrt(np.maximum(0.0, 1 - sin2_t))
    rs = (cos_i - eta * cos_t) / (cos_i + eta * cos_t)
    rp = (eta * cos_i - cos_t) / (eta * cos_i + cos_t)
    return np.where(tir, 1.0, 0.5 * (rs * rs + rp * rp))


def inside_glass_expected(data):
    """(H, W) closed form of :func:`inside_glass` at nbounces 1, ks 0: the
    primary ray leaves the glass (eta -> 1): pixel = (1 - F)·background
    (the refracted child sees the background; the reflected child hits the
    glass again, shows its specular term 0 and may spawn nothing)."""
    sh = data["scene"]["shapes"][0]
    eta = sh["material"]["refractiveindex"]
    o, d = camera_rays(data)
    _, t1 = _hit_sphere(o, d, sh["center"], sh["radius"])
    p = o + t1[:, None] * d
    cos_i = np.abs(np.sum((p - np.asarray(sh["center"])) / sh["radius"] * d, axis=1))
    f = fresnel(cos_i, 1.0 / eta)
    c = data["camera"]
    return (1 - f).reshape(c["height"], c["width"])


def eta_sphere_expected(data):
    """(H, W, 3) closed form of :func:`eta_sphere`: F(θ) on the ball (the
    reflected child sees the white background, the refracted one hits the ball
    from inside and shows its specular term 0), background elsewhere."""
    sh = data["scene"]["shapes"][0]
    eta = sh["material"]["refractiveindex"]
    o, d = camera_rays(data)
    t0, _ = _hit_sphere(o, d, sh["center"], sh["radius"])
    hit = np.isfinite(t0) & (t0 > 0)
    p = o + np.where(hit, t0, 0)[:, None] * d
    cos_i = np.abs(np.sum((p - np.asarray(sh["center"])) / sh["radius"] * d, axis=1))
    bg = np.asarray(data["scene"]["backgroundcolor"], dtype=np.float64)
    img = np.where(hit[:, None], fresnel(cos_i, eta)[:, None] * bg[None], bg[None])
    c = data["camera"]
    return img.reshape(c["height"], c["width"], 3)


# --- the program -------------------------------------------------------------------------

def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--width", type=int, default=160)
    ap.add_argument("--height", type=int, default=120)
    ap.add_argument("--out", default=None, help="folder for PNGs of every render (optional)")
    ap.add_argument("--off", action="append", default=[], choices=TECHNIQUES,
                    help="render the cases (not the references) with this technique off")
    args = ap.parse_args()
    import tracer
    from PIL import Image
    print(f"tracer from {os.path.dirname(tracer.__file__)}; {args.width}x{args.height}; "
          f"share of pixels within {ATOL:g} of the float64 reference")
    print("(exact: the float64 image against the closed form, where there is one)")
    print(f"{'case':<36} {'float32':>8} {'float64':>8} {'exact':>8}")
    refs = {}
    OFF.update(args.off)
    if args.off:
        print(f"switched off in the cases: {', '.join(args.off)}")
    for name, (data, ref, scene_dir, exact) in cases(args.width, args.height).items():
        key = json.dumps(ref, sort_keys=True)
        row = []
        try:
            if key not in refs:
                OFF.clear()                      # references: everything on
                refs[key] = render_image(ref, True, scene_dir)
                OFF.update(args.off)
            for double in (False, True):
                img = render_image(data, double, scene_dir)
                row.append(f"{share_within(img, refs[key]):8.4f}")
                if args.out:
                    os.makedirs(args.out, exist_ok=True)
                    safe = "".join(ch if ch.isalnum() else "_" for ch in name)
                    bits = "f64" if double else "f32"
                    Image.fromarray((np.clip(img, 0, 1) * 255 + 0.5).astype(np.uint8)).save(
                        os.path.join(args.out, f"{safe}_{bits}.png"))
            row.append(f"{share_within(img, exact(data)):8.4f}" if exact else f"{'-':>8}")
        except tracer.SceneError as e:
            row = [f"SceneError: {e}"]
        except Exception as e:                  # a crash is a result of this table too
            row = [f"{type(e).__name__}: {e}"[:80]]
        print(f"{name:<36} {' '.join(row)}", flush=True)


if __name__ == "__main__":
    main()
