"""Features: the frozen record of which effects a scene's kernel contains.

Kernel code branches on these in Python while it is traced, so a scene
without glass compiles no refraction code. Values do not enter this record;
structure does (which primitive types, which effects, render mode, ray-tree
depth), so changing a value does not change the kernel -- except where a
value decides whether code can be reached at all: a coefficient that is 0 on
every material (kd, ks, ka), a mirror's reflectivity of 0 or 1, nbounces 0.
Changing such a value through tracer.traverse re-derives the features
(``params.update()`` calls ``scene.derive_features()``), so it may compile a
new kernel; any other value change re-uses the compiled one.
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
        "mirrors": False,      # some mirror: its local shading weighted by 1 - r
        "glass": False,        # some isrefractive material: only its specular term shows locally
        "reflection": False,   # reflected child rays of mirrors (nbounces > 0)
        "refraction": False,   # reflected and refracted child rays of glass (nbounces > 0)
        "textures": False,
        "shading_normals": False,  # interpolated per-vertex normals (meshes that have them)
        "lens": False,         # thin lens with aperture > 0
        "jitter": False,       # samples not at the pixel centre
        # Robustness techniques that cost time (issue 9; docs/design.md "Numerical
        # robustness"): on by default, switchable to measure what they buy.
        "precise_quadrics": True,  # sphere/cylinder tests and hit points in float64
        "edge_fallback": True,     # triangle edge functions that are 0 redone in float64
        "triangle_t_bound": True,  # triangle hits only beyond t's rounding-error bound
        "count_rays": False,       # count the rays traced (render stats "rays"; the study)
    }
    EFFECTS = ("triangles", "spheres", "cylinders", "shadows", "specular", "mirrors", "glass",
               "reflection", "refraction", "textures", "shading_normals")

    def __init__(self, **kw):
        unknown = set(kw) - set(self.FIELDS)
        if unknown:
            raise TypeError(f"unknown feature(s): {', '.join(sorted(unknown))}")
        for k, v in self.FIELDS.items():
            object.__setattr__(self, k, kw.get(k, v))
        object.__setattr__(self, "_cached", None)

    def __setattr__(self, k, v):
        raise AttributeError("Features is frozen; use .replace(...)")

    def _key(self):
        # (kept once made: recording keys hash the features thousands of
        # times a fit step with edge terms, tracer.diff.replay)
        if self._cached is None:
            k = tuple(getattr(self, f) for f in self.FIELDS)
            object.__setattr__(self, "_cached", (k, hash(k)))
        return self._cached[0]

    def __eq__(self, other):
        return isinstance(other, Features) and self._key() == other._key()

    def __hash__(self):
        self._key()
        return self._cached[1]

    def __getstate__(self):
        # (not the cached hash: a str's hash differs from process to process)
        return {k: getattr(self, k) for k in self.FIELDS}

    def __setstate__(self, state):
        for k, v in state.items():
            object.__setattr__(self, k, v)
        object.__setattr__(self, "_cached", None)

    def __repr__(self):
        return f"Features(mode={self.mode!r}, nbounces={self.nbounces}, {', '.join(self.names())})"

    def replace(self, **kw):
        return Features(**{**{k: getattr(self, k) for k in self.FIELDS}, **kw})

    @classmethod
    def of(cls, desc, spp=None, pattern=None, has_normals=False):
        """The features a scene calls for (has_normals: some mesh has vertex normals).

        Only code that can change the image is listed (SCENE_FORMAT.md,
        "Shading"): local shading at a hit is ka·cd + Σ (kd·cd·D + ks·cs·S)
        over the lights; a mirror shows (1 - r) of it, glass only the S terms
        (nothing in physical mode). Hence, per material, which terms can show:
        a mirror of r = 1 shows none (one of r = 0 is a plain surface), glass
        only S. Then shadow rays are needed only if some shown term has kd > 0
        or ks > 0 (and lights exist), the specular lobe only if some shown S
        has ks > 0, a texture lookup only if a textured material shows cd with
        ka > 0 or kd > 0, and child rays only below nbounces > 0 (the mirror
        and glass weighting stays at depth 0: `mirrors`, `glass`). Whether a
        shape is ever seen is not decided here (that would take tracing).
        """
        types = {s.type for s in desc.shapes}
        mode = desc.rendermode
        shading = mode != "binary"
        lit = shading and bool(desc.lights)
        mats = [s.material for s in desc.shapes]
        glass = [m for m in mats if m.isrefractive]
        mirrors = [m for m in mats if m.isreflective and not m.isrefractive and m.reflectivity > 0]
        # Materials whose ambient and diffuse terms can show (cd is read) and
        # those whose specular lobe can show.
        plain = [m for m in mats if not m.isrefractive and not (
            m.isreflective and m.reflectivity >= 1)]
        spec = plain + glass if mode == "phong" else []
        shows_cd = lambda m: (mode != "physical" and m.ka > 0) or (lit and m.kd > 0)
        pattern = pattern or desc.sampling.pattern
        bounces = desc.nbounces > 0
        return cls(
            mode=mode,
            nbounces=desc.nbounces,
            triangles=bool(types & {"triangle", "plane", "trianglemesh"}),
            spheres="sphere" in types,
            cylinders="cylinder" in types,
            shadows=lit and (any(m.kd > 0 for m in plain) or any(m.ks > 0 for m in spec)),
            specular=lit and any(m.ks > 0 for m in spec),
            mirrors=shading and bool(mirrors),
            glass=shading and bool(glass),
            reflection=shading and bounces and bool(mirrors),
            refraction=shading and bounces and bool(glass),
            textures=shading and any(m.texture and shows_cd(m) for m in plain),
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
