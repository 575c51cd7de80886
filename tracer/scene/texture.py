"""Texture files -> host images: PNG/JPEG/TIFF/... through Pillow, EXR
through OpenEXR.

Each image comes back as (h, w, 3) float32 with row 0 at the top, together
with a flag saying whether it was stored as 8-bit (sRGB-encoded: decoded to
linear in physical mode) or as linear values. Integer images are scaled by
their own range (8-bit by 1/255, 16-bit by 1/65535, 32-bit by 1/(2^31 - 1)),
float images (TIFF "F", EXR) are taken as stored. Texels must be finite, >= 0
and within the precision's radiometric limit: a negative texel is a negative
reflectance, i.e. negative radiance.
"""
import io
import struct

import numpy as np

from .. import tolerances as tol
from ..errors import SceneError
from .files import read_bounded, shorten

EXR_MAGIC = b"\x76\x2f\x31\x01"

# Integer full scale of Pillow's integer modes, found from the raw mode the
# file was decoded with ("I" holds 16-bit PNGs as well as 32-bit TIFFs).
_INT_SCALE = {"8": 255.0, "16": 65535.0, "32": 2.0**31 - 1}


def _int_scale(im):
    raw = "".join(str(a) for t in getattr(im, "tile", []) for a in (t[3] if isinstance(t[3], tuple) else (t[3],)))
    if im.mode.startswith("I;16") or "16" in raw:
        return _INT_SCALE["16"]
    if "8" in raw and "32" not in raw:
        return _INT_SCALE["8"]
    return _INT_SCALE["32"]


def _pillow(data, fail):
    from PIL import Image, UnidentifiedImageError
    bomb_limit = Image.MAX_IMAGE_PIXELS
    Image.MAX_IMAGE_PIXELS = None      # the size is checked below, with the reason, before decoding
    try:
        with Image.open(io.BytesIO(data)) as im:
            w, h = im.size
            if w * h > tol.MAX_TEXTURE_PIXELS:
                fail(f"{w}x{h} texels is more than the {tol.MAX_TEXTURE_PIXELS} tracer loads")
            scale = _int_scale(im) if im.mode.startswith("I") else None
            im.load()
            eight = False
            if im.mode.startswith("I"):
                a = np.asarray(im).astype(np.float64) / scale
                a = np.repeat(a[..., None], 3, axis=2)
            elif im.mode == "F":
                a = np.repeat(np.asarray(im, dtype=np.float64)[..., None], 3, axis=2)
            else:
                a = np.asarray(im.convert("RGB"), dtype=np.float64) / 255.0
                eight = True
    except SceneError:
        raise
    except (OSError, UnidentifiedImageError, ValueError, SyntaxError, EOFError,
            Image.DecompressionBombError, MemoryError, IndexError, TypeError, KeyError,
            struct.error) as e:     # Pillow raises all of these on corrupt files
        fail(f"{type(e).__name__}: {shorten(e)}")
    finally:
        Image.MAX_IMAGE_PIXELS = bomb_limit
    return a, eight


def _exr_size(data):
    """(width, height) from the dataWindow attribute of an EXR header, or None.

    Read here because OpenEXR.File decodes every pixel as it opens the file:
    a corrupt header claiming 2^31 x 2^31 pixels must be refused before."""
    i = 8                                    # magic, version
    while i < len(data) and data[i] != 0:   # attributes: name\0 type\0 size value
        j = data.find(b"\0", i)
        k = data.find(b"\0", j + 1)
        if j < 0 or k < 0 or k + 5 > len(data):
            return None
        name, size = data[i:j], struct.unpack("<i", data[k + 1:k + 5])[0]
        if size < 0:
            return None
        if name == b"dataWindow" and size == 16 and k + 21 <= len(data):
            x0, y0, x1, y1 = struct.unpack("<4i", data[k + 5:k + 21])
            return x1 - x0 + 1, y1 - y0 + 1
        i = k + 5 + size
    return None


def _exr(data, fail):
    import OpenEXR
    size = _exr_size(data)
    if size is None:
        fail("not a valid EXR header (no dataWindow)")
    w, h = size
    if w <= 0 or h <= 0:
        fail(f"EXR data window of {w}x{h} texels is empty")
    if w * h > tol.MAX_TEXTURE_PIXELS:
        fail(f"{w}x{h} texels is more than the {tol.MAX_TEXTURE_PIXELS} tracer loads")
    try:
        with OpenEXR.File(io.BytesIO(data), separate_channels=True) as f:
            ch = {k: np.asarray(v.pixels) for k, v in f.channels().items()}
    except SceneError:
        raise
    except Exception as e:       # OpenEXR raises RuntimeError and others on corrupt files
        fail(f"{type(e).__name__}: {shorten(e)}")
    names = [c for c in ("R", "G", "B") if c in ch]
    if len(names) == 3:
        a = np.stack([ch[c] for c in names], axis=-1)
    elif "Y" in ch:
        a = np.repeat(ch["Y"][..., None], 3, axis=2)
    else:
        fail(f"EXR channels {shorten(', '.join(sorted(ch)))}: expected R, G, B or Y")
    return a.astype(np.float64), False


def load_texture_image(desc, path):
    """Read a texture. Returns (pixels (h, w, 3) float32 with row 0 at the top,
    is_8bit). Raises SceneError naming the shape's texture field and the path."""
    where = next(f"{s.path}.material.texture" for s in desc.shapes if s.material.texture == path)
    return read_texture(desc.file, where, path)


def read_texture(file, where, path):
    """load_texture_image's work: errors name `file` and the field `where`."""
    shown = shorten(path)

    def fail(reason):
        raise SceneError(file, where, f"cannot read texture {shown}: {reason}")

    data, why = read_bounded(path, tol.MAX_TEXTURE_BYTES, "texture")
    if data is None:
        fail(why)
    a, eight = (_exr if data[:4] == EXR_MAGIC else _pillow)(data, fail)
    if a.ndim != 3 or a.shape[0] == 0 or a.shape[1] == 0 or a.shape[2] != 3:
        raise SceneError(file, where, f"texture {shown} is empty")
    from ..types import T
    double = T().double              # the precision the scene is being built for
    hi = tol.validation_limits(double).max_radiometric
    if not np.all(np.isfinite(a)):
        raise SceneError(file, where, f"texture {shown} has non-finite texels")
    if a.min() < 0:
        raise SceneError(file, where, f"texture {shown} has negative texels (min {a.min():.3g}); "
                                           f"texels are reflectances and must be >= 0")
    if a.max() > hi:
        raise SceneError(file, where,
                         f"texture {shown} has a texel of {a.max():.3g}; expected <= {hi:g} "
                         f"({tol.precision_name(double)} radiometric values)")
    return np.ascontiguousarray(a, dtype=np.float32), eight
