"""Features: the frozen record of which effects a scene's kernel contains.

Kernel code branches on these in Python while it is traced, so a scene
without glass compiles no refraction code. Values never enter this record;
only structure does (which primitive types, which effects, render mode,
ray-tree depth), so changing a value never changes the kernel.
"""

class Features:
    """Frozen record (a plain class, not a dataclass: @dr.syntax would treat a
    dataclass as loop state and try to assign its fields)."""

    FIELDS = {
        "mode": None,          # "binary" | "phong" | "physical"
        "nbounces": None,      # max depth of the ray tree
        "triangles": False,
        "spheres": False,
        "cylinders": False,
        "shadows": False,      # point lights with shadow rays
        "specular": False,     # Blinn-Phong lobe (some ks > 0)
        "reflection": False,   # some isreflective material
        "refraction": False,   # some isrefractive material
        "textures": False,
        "shading_normals": False,  # interpolated per-vertex normals (meshes that have them)
        "lens": False,         # thin lens with aperture > 0
        "jitter": False,       # samples not at the pixel centre
        # Robustness techniques that cost time (issue 9; README "Numerical
        # robustness"): on by default, switchable to measure what they buy.
        "precise_quadrics": True,  # sphere/cylinder tests and hit points in float64
        "edge_fallback": True,     # triangle edge functions that are 0 redone in float64
        "triangle_t_bound": True,  # triangle hits only beyond t's rounding-error bound
        "count_rays": False,       # count the rays traced (render stats "rays"; the study)
    }
    EFFECTS = ("triangles", "spheres", "cylinders", "shadows", "specular",
               "reflection", "refraction", "textures", "shading_normals")

    def __init__(self, **kw):
        unknown = set(kw) - set(self.FIELDS)
        if unknown:
            raise TypeError(f"unknown feature(s): {', '.join(sorted(unknown))}")
        for k, v in self.FIELDS.items():
            object.__setattr__(self, k, kw.get(k, v))

    def __setattr__(self, k, v):
        raise AttributeError("Features is frozen; use .replace(...)")

    def _key(self):
        return tuple(getattr(self, k) for k in self.FIELDS)

    def __eq__(self, other):
        return isinstance(other, Features) and self._key() == other._key()

    def __hash__(self):
        return hash(self._key())

    def __repr__(self):
        return f"Features(mode={self.mode!r}, nbounces={self.nbounces}, {', '.join(self.names())})"

    def replace(self, **kw):
        return Features(**{**{k: getattr(self, k) for k in self.FIELDS}, **kw})

    @classmethod
    def of(cls, desc, spp=None, pattern=None, has_normals=False):
        """The features a scene calls for (has_normals: some mesh has vertex normals)."""
        types = {s.type for s in desc.shapes}
        shading = desc.rendermode != "binary"
        mats = [s.material for s in desc.shapes]
        pattern = pattern or desc.sampling.pattern
        return cls(
            mode=desc.rendermode,
            nbounces=desc.nbounces,
            triangles=bool(types & {"triangle", "plane", "trianglemesh"}),
            spheres="sphere" in types,
            cylinders="cylinder" in types,
            shadows=shading and bool(desc.lights),
            specular=desc.rendermode == "phong" and bool(desc.lights) and any(m.ks > 0 for m in mats),
            # Even at nbounces = 0 a mirror shows only (1 - r) of its local
            # shading and glass only its specular term, so these stay on.
            reflection=shading and any(m.isreflective and not m.isrefractive for m in mats),
            refraction=shading and any(m.isrefractive for m in mats),
            textures=shading and any(m.texture for m in mats),
            shading_normals=shading and has_normals,
            lens=desc.camera.type == "thinlens" and desc.camera.aperture > 0,
            jitter=pattern != "center",
        )

    def all_on(self):
        """Every effect compiled in (for tests: the image must not change)."""
        return self.replace(**{k: True for k in self.EFFECTS})

    def names(self):
        """The effects compiled in, as a list of names."""
        return [k for k in self.FIELDS if getattr(self, k) is True]
