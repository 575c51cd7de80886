"""Images: linear float32 pixels, saved as PNG, EXR or PPM (SCENE_FORMAT.md, "Display").

``phong`` and ``binary`` values are display values: clamped to [0, 1] and
written without gamma (as the coursework's PPM output); ``exposure`` is
ignored. ``physical`` values are radiance: multiplied by ``exposure`` and
sRGB-encoded for PNG/PPM. EXR always holds the linear values computed.
"""
import os

import numpy as np


def srgb_encode(x):
    x = np.clip(x, 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)


class Image:
    """A rendered image.

    tensor : Dr.Jit TensorXf (H, W, 3), linear, with gradients when the scene
    parameters have them; mode : render mode; exposure : used for physical
    display; stats : dict of what the render did (features, kernels, times).
    """

    def __init__(self, tensor, mode, exposure=1.0, stats=None):
        self.tensor = tensor
        self.mode = mode
        self.exposure = float(exposure)
        self.stats = stats or {}
        self._np = None

    @property
    def shape(self):
        return tuple(self.tensor.shape)

    def numpy(self):
        """(H, W, 3) float32 linear values."""
        if self._np is None:
            import drjit as dr
            self._np = np.asarray(dr.detach(self.tensor).numpy(), dtype=np.float32).reshape(self.shape)
        return self._np

    def display(self):
        """(H, W, 3) float values in [0, 1] as shown (rule of SCENE_FORMAT.md)."""
        x = self.numpy()
        if self.mode == "physical":
            return srgb_encode(x * self.exposure)
        return np.clip(x, 0.0, 1.0)

    def to_uint8(self):
        return (self.display() * 255.0 + 0.5).astype(np.uint8)

    def save(self, path):
        """Write .png, .exr (linear float) or .ppm (binary P6), by extension."""
        path = os.fspath(path)
        ext = os.path.splitext(path)[1].lower()
        os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
        if ext == ".png":
            from PIL import Image as PILImage
            PILImage.fromarray(self.to_uint8(), "RGB").save(path)
        elif ext == ".ppm":
            h, w, _ = self.shape
            with open(path, "wb") as f:
                f.write(b"P6\n%d %d\n255\n" % (w, h))
                f.write(self.to_uint8().tobytes())
        elif ext == ".exr":
            import OpenEXR
            px = np.ascontiguousarray(self.numpy(), dtype=np.float32)
            with OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage},
                              {"RGB": px}) as f:
                f.write(path)
        else:
            raise ValueError(f"cannot save {path!r}: unknown image extension {ext!r} "
                             f"(use .png, .exr or .ppm)")
        return path

    def __repr__(self):
        h, w, _ = self.shape
        return f"Image({w}x{h}, mode={self.mode})"
