"""Host tables -> Scene: Dr.Jit arrays (structure of arrays), all opaque.

Every value the kernel reads (vertices, radii, materials, lights, camera)
lives in an evaluated Dr.Jit array, never in a literal, so changing a value
re-uses the compiled kernel. Empty tables are padded with one unused entry so
that a kernel compiled with a feature forced on still finds its arrays.
"""
import numpy as np
import drjit as dr

from ..errors import VariantError
from ..types import T
from ..accel.bvh import NODE_WORDS, device_nodes, root_box
from ..accel.wide import device_nodes4
from ..geometry import cylinder, sphere, triangle
from .build import MATERIAL_COLORS, MATERIAL_FLAGS, MATERIAL_SCALARS, HostScene, camera_frame
from .features import Features


def _pad(a, width):
    a = np.asarray(a, dtype=np.float64).reshape(-1, width)
    if len(a) == 0:
        a = np.zeros((1, width))
    return a


# Alignment (bytes) of the host buffers that device arrays wrap: more than
# the widest packet Dr.Jit loads (16 doubles = 128 bytes).
ALIGN = 256


def device_array(cls, a):
    """A Dr.Jit array of type `cls` holding a copy of the numpy array `a`
    (flattened; cast to cls's element type), in a host buffer aligned to
    ALIGN bytes.

    Dr.Jit wraps a numpy buffer without copying it, and whether a kernel
    loads it with packet loads (``align 64``) or element by element
    (``align 1``) depends on the buffer's address, which depends on where
    numpy allocated it. Every kernel reading such arrays then had one hash
    per combination of its inputs' alignments: the same scene compiled anew
    (no cache hit, no shared recording) from call to call, and a packet
    gather silently became separate gathers. An aligned copy makes every
    upload load the same way, with no copy kernel.
    """
    dtype = np.dtype(_DTYPES[dr.type_v(cls)])
    a = np.asarray(a).reshape(-1)
    nbytes = a.size * dtype.itemsize
    buf = np.empty(nbytes + ALIGN, np.uint8)
    off = (-buf.ctypes.data) % ALIGN
    out = buf[off:off + nbytes].view(dtype)
    out[:] = a              # (cast while copied: one pass over a column of an (n, 3) array)
    return cls(out)


_DTYPES = {dr.VarType.Float32: np.float32, dr.VarType.Float64: np.float64,
           dr.VarType.UInt32: np.uint32, dr.VarType.Int32: np.int32,
           dr.VarType.UInt64: np.uint64, dr.VarType.Bool: np.bool_}


class TexelLookup:
    """A texture's bilinear, repeat-wrapped lookup (``eval(pos, active)``)
    made of gathers from its (h, w, c) TensorXf of texels: the values of
    Dr.Jit's Texture2f.eval bit for bit (Dr.Jit's own formula: position
    times resolution minus 0.5, the four corners' weights as products, each
    added by a fused multiply-add), and differentiable w.r.t. the texels.
    A dr.freeze recording can take it where it cannot build a Texture2f
    (tracer.opt.Fit's recorded texture steps)."""

    def __init__(self, tensor):
        self._tensor = tensor
        self.height, self.width, self.channels = (int(n) for n in tensor.shape)

    def tensor(self):
        """The texels (as Texture2f.tensor())."""
        return self._tensor

    def eval(self, pos, active=True):
        t = T()
        w, h, c = self.width, self.height, self.channels
        px, py = dr.fma(pos[0], w, -0.5), dr.fma(pos[1], h, -0.5)
        ix, iy = t.Int32(dr.floor(px)), t.Int32(dr.floor(py))
        fx, fy = px - t.Float(ix), py - t.Float(iy)
        wx, wy = (1.0 - fx, fx), (1.0 - fy, fy)

        def wrap(i, n):
            m = i % n
            return t.UInt32(dr.select(m < 0, m + n, m))
        flat = self._tensor.array
        out = [t.Float(0.0)] * c
        for corner in range(4):
            bx, by = corner & 1, corner >> 1
            idx = (wrap(iy + by, h) * w + wrap(ix + bx, w)) * c
            weight = wx[bx] * wy[by]
            for ch in range(c):
                out[ch] = dr.fma(dr.gather(t.Float, flat, idx + ch, active), weight, out[ch])
        return out


def float_array(a):
    t = T()
    a = np.asarray(a)
    if a.dtype.kind != "f":
        a = a.astype(np.float64)         # (integers through float64, as always)
    a = a.reshape(-1)
    if len(a) == 1:
        # Width-1 arrays made from numpy buffers were loaded with a varying
        # alignment annotation (align 1 vs 4), which changed the kernel hash
        # and recompiled on a value change; dr.opaque allocates them itself.
        return dr.opaque(t.Float, float(a[0]))
    return device_array(t.Float, a)


def uint_array(a):
    a = np.asarray(a).reshape(-1).astype(np.uint32)
    if len(a) == 0:
        a = np.zeros(1, np.uint32)
    return device_array(T().UInt32, a)


def _words64(u32):
    """A uint32 table as UInt64 words (pairs of 32-bit words, little-endian:
    the first of a pair is the low half), for 64-bit gathers."""
    u32 = np.ascontiguousarray(u32, dtype=np.uint32)
    return device_array(T().UInt64, u32.view(np.uint64))


def vec3_array(a):
    a = _pad(a, 3)
    x = T().Array3f(*(float_array(a[:, i]) for i in range(3)))
    dr.make_opaque(x)
    return x


class Camera:
    """Camera parameters on the device (each a width-1 opaque array).

    The ``*_h`` values are the host's, in world coordinates; the device
    origin is relative to `origin` (the scene's camera-relative frame,
    HostScene.origin), subtracted in float64."""

    def __init__(self, desc, origin):
        self.desc = desc
        self.origin_w = np.asarray(origin, dtype=np.float64)
        self.width, self.height = desc.width, desc.height
        # The image size as opaque device values (pixel index -> column and
        # row, pixel -> screen): kernels do not bake it in, so one kernel
        # serves every resolution (a literal compiled a kernel per width:
        # a sweep's or the explorer's preview size, a study, each test size)
        # (1 / W and 1 / H as the reciprocals a literal divisor became: LLVM
        # turns x / literal into x * (1 / literal), and a division by an
        # opaque value rounds differently; multiplying keeps every image
        # bit for bit the one of the literal kernels)
        self.width_u = dr.opaque(T().UInt32, desc.width)
        self.width_f = float_array([desc.width])
        self.height_f = float_array([desc.height])
        self.inv_width = float_array([1.0 / desc.width])
        self.inv_height = float_array([1.0 / desc.height])
        self.aspect = float_array([desc.width / desc.height])
        self.set(desc.position, desc.look_at, desc.up, desc.fov, desc.exposure)

    def set(self, position, look_at, up, fov, exposure, aperture=None, focus_distance=None):
        self.position_h, self.look_at_h, self.up_h, self.fov_h, self.exposure_h = \
            tuple(position), tuple(look_at), tuple(up), float(fov), float(exposure)
        f, r, u, tan_half = camera_frame(position, look_at, up, fov)
        self.origin = vec3_array([np.asarray(position, dtype=np.float64) - self.origin_w])
        self.forward, self.right, self.up = vec3_array([f]), vec3_array([r]), vec3_array([u])
        self.tan_half = float_array([tan_half])
        self.exposure = float_array([exposure])
        self.aperture_h = float(self.desc.aperture if aperture is None else aperture)
        self.focus_distance_h = float(self.desc.focus_distance if focus_distance is None
                                      else focus_distance)
        self.aperture = float_array([self.aperture_h])
        self.focus_distance = float_array([self.focus_distance_h])
        self._packed = None                      # the frame's values for lanes (attach, frame)

    def attach(self, ad):
        """Carry the gradients of Dr.Jit camera values into the device
        camera: ad = {"position", "lookAt", "upVector": Array3f (world),
        "fov", "aperture", "focusdistance": Float}. Each device value keeps
        its host value (dr.replace_grad: the image is bit for bit the plain
        one) and takes the derivative of camera_frame's formulas evaluated
        on the device."""
        if not ad:
            return
        t = T()
        host = {"position": self.position_h, "lookAt": self.look_at_h, "upVector": self.up_h}
        pos, look, up = [t.Array3f(ad[k]) if k in ad else t.Array3f(*host[k])
                         for k in ("position", "lookAt", "upVector")]
        fov = t.Float(ad["fov"]) if "fov" in ad else t.Float(self.fov_h)
        f = dr.normalize(look - pos)
        r = dr.normalize(dr.cross(f, up))
        u = dr.cross(r, f)
        o = pos - vec3_array([self.origin_w])
        self.origin = dr.replace_grad(self.origin, o)
        self.forward = dr.replace_grad(self.forward, f)
        self.right = dr.replace_grad(self.right, r)
        self.up = dr.replace_grad(self.up, u)
        self.tan_half = dr.replace_grad(self.tan_half, dr.tan(fov * (dr.pi / 360.0)))
        packed = dr.zeros(t.Float, 13)
        values = [*self.origin, *self.forward, *self.right, *self.up, self.tan_half]
        for k, v in enumerate(values):
            dr.scatter(packed, v, t.UInt32(k))
        self._packed = packed
        if "aperture" in ad:
            self.aperture = dr.replace_grad(self.aperture, t.Float(ad["aperture"]))
        if "focusdistance" in ad:
            self.focus_distance = dr.replace_grad(self.focus_distance, t.Float(ad["focusdistance"]))

    def frame(self, n):
        """(origin, forward, right, up, tan_half) for n lanes. Where the
        camera carries gradients they are gathered per lane from one packed
        array, so the backward pass scatter-adds into it inside its kernels:
        a width-1 value used at width n takes a reduction launch (two
        kernels) per use and component in Dr.Jit's backward pass (a step of
        examples/fit_camera.py: 166 reductions)."""
        if self._packed is None:
            return self.origin, self.forward, self.right, self.up, self.tan_half
        t = T()
        idx = dr.zeros(t.UInt32, n)
        g = lambda k: dr.gather(t.Float, self._packed, idx + k)
        v = lambda k: t.Array3f(g(k), g(k + 1), g(k + 2))
        return v(0), v(3), v(6), v(9), g(12)

    def grad_enabled(self):
        """Whether any device camera value carries gradients."""
        return any(dr.grad_enabled(a) for a in (self.origin, self.forward, self.right, self.up,
                                                self.tan_half, self.aperture, self.focus_distance))


NODE_WIDTH = 4    # the BVH layout scenes trace with (Scene.use_node_width): 4-wide, see docs/performance.md


class Scene:
    """A loaded scene: its description, features and device arrays.

    Attributes are Dr.Jit arrays indexed by primitive, shape or light id;
    each primitive module of tracer.geometry documents its table (``tri_f``,
    ``tri_nf``, ``sph_f``, ``cyl_f``); ``node_w`` holds the BVH's 16-word node
    records as 8 64-bit words each (4-wide: ``tracer.accel.wide.device_nodes4``,
    or binary: ``tracer.accel.bvh.device_nodes``; ``node_width`` says
    which, ``use_node_width`` switches). Positions are relative
    to ``origin`` (the camera's world position at load).
    """

    def __init__(self, host: HostScene):
        t = T()
        d = host.desc
        self.desc, self.host = d, host
        self.types = t
        self.features = self.derive_features()
        self.textures = [self._texture(img, eight) for img, eight in host.texture_images]
        self.upload_geometry()
        self.n_shapes = len(d.shapes)
        self.mat = {}
        for k in MATERIAL_SCALARS + MATERIAL_FLAGS + ("texture",):
            self.mat[k] = float_array(_pad(host.materials[k], 1))
        for k in MATERIAL_COLORS:
            self.mat[k] = vec3_array(host.materials[k])
        self.n_lights = len(d.lights)
        self.light_p = vec3_array(host.light_p)
        self.light_p_on_host = True          # host.light_p is what light_p holds (params._upload)
        self.light_i = vec3_array(host.light_i)
        self.background = vec3_array([d.background])
        self.origin = host.origin            # world position of the device coordinates' 0
        self.camera = Camera(d.camera, host.origin)

    def upload_geometry(self):
        """(Re-)create the primitive tables and the BVH's node records from
        the host copy (a geometry parameter changed them; same widths and
        layout, so the kernel is the same)."""
        host = self.host
        self.tri_f = float_array(_pad(triangle.table_np(host.tri_v), triangle.STRIDE))
        self.tri_uv = float_array(_pad(host.tri_uv.reshape(-1, 6), 6))
        self.tri_shape = uint_array(host.tri_shape)
        self.tri_nf = float_array(_pad(triangle.table_np(host.tri_n), triangle.STRIDE))
        self.sph_f = float_array(_pad(sphere.table_np(host.sph_c, host.sph_r), sphere.WORDS))
        self.sph_shape = uint_array(host.sph_shape)
        self.cyl_f = float_array(_pad(cylinder.table_np(host.cyl_c, host.cyl_a, host.cyl_r, host.cyl_h),
                                 cylinder.WORDS))
        self.cyl_shape = uint_array(host.cyl_shape)
        self.n_prims = host.n_prims
        self.tri_leaf_order = host.tri_leaf_order
        if host.bvh is not None:
            self.prim_refs = uint_array(host.prim_refs)
        else:
            self.prim_refs = uint_array([])
        self.use_node_width(getattr(self, "node_width", NODE_WIDTH))

    def use_node_width(self, width):
        """Upload the BVH as binary (2) or 4-wide quantised (4) node records
        (tracer.accel.wide) and trace with that layout from now on (each
        compiles its own kernel). A tree the wide layout cannot hold stays
        binary. Returns the width in use."""
        host = self.host
        rec = None
        if host.bvh is not None and width == 4:
            rec = device_nodes4(host.bvh)
        if rec is not None:
            self.node_width = 4
        else:
            self.node_width = 2
            rec = device_nodes(host.bvh) if host.bvh is not None else np.zeros(NODE_WORDS, np.uint32)
        self.node_w = _words64(rec)
        # the root's box (its children's union, as the binary tree stores
        # them) for the traversal of small scenes (traverse.unrolls)
        lo = hi = np.zeros(3, np.float32)
        if host.bvh is not None:
            lo, hi = root_box(host.bvh)
        self.root_lo, self.root_hi = vec3_array([lo]), vec3_array([hi])
        return self.node_width

    def _texture(self, img, eight_bit):
        """Texture2f of one image: bilinear, repeat wrap. In physical mode
        8-bit textures are sRGB-decoded to linear; in phong mode texels are
        used as stored (like diffusecolor)."""
        t = T()
        if self.desc.rendermode == "physical" and eight_bit:
            img = np.where(img <= 0.04045, img / 12.92, ((img + 0.055) / 1.055) ** 2.4).astype(np.float32)
        return t.Texture2f(t.TensorXf(img.astype(np.float64 if t.double else np.float32)),
                           filter_mode=dr.FilterMode.Linear, wrap_mode=dr.WrapMode.Repeat)

    def device_rays(self, o, d):
        """World-space rays as the kernels take them: o (n, 3) and d (n, 3)
        numpy arrays -> (Array3f origins relative to ``origin``, subtracted
        in float64, Array3f directions)."""
        t = T()
        o = np.asarray(o, dtype=np.float64).reshape(-1, 3) - self.origin
        d = np.asarray(d, dtype=np.float64).reshape(-1, 3)
        return (t.Array3f(*(device_array(t.Float, o[:, k]) for k in range(3))),
                t.Array3f(*(device_array(t.Float, d[:, k]) for k in range(3))))

    def check_variant(self, what):
        """Raise VariantError unless the current variant (tracer.T()) is the
        one this scene was loaded under (``self.types``): its device arrays
        are of that variant's types, and Dr.Jit cannot mix them with the
        current one's. `what` names the call in the message."""
        cur = T()
        if cur.name != self.types.name:
            raise VariantError(
                f"{what}: this scene was loaded under variant {self.types.name!r} but the current "
                f"variant is {cur.name!r} (tracer.set_variant was called after loading); load the "
                f"scene again under the current variant, or switch back to {self.types.name!r}")

    def carries_gradients(self):
        """Whether any value a render reads has gradients enabled: the
        materials, lights, background, geometry, textures and the camera
        (the integrators then keep their loops differentiable; a texture
        with gradients left the Whitted tree's loop without its
        max_iterations hint, and reverse mode raised there)."""
        arrays = list(self.mat.values()) + [self.light_p, self.light_i, self.background,
                                            self.tri_f, self.sph_f, self.cyl_f]
        arrays += [tex.tensor() for tex in self.textures]
        return any(dr.grad_enabled(a) for a in arrays) or self.camera.grad_enabled()

    def derive_features(self):
        return Features.of(self.desc, has_normals=bool(np.any(self.host.tri_n)))

    def __repr__(self):
        return (f"Scene({self.desc.file!r}: {self.n_shapes} shapes, {self.n_prims} primitives, "
                f"{self.n_lights} lights, {self.desc.camera.width}x{self.desc.camera.height}, "
                f"mode {self.desc.rendermode})")
