"""Images: numpy shape, display rule, PNG/EXR/PPM round trips."""
import numpy as np
import pytest
from PIL import Image as PILImage

import tracer
from tracer.image import Image, srgb_encode


def make(mode, values):
    t = tracer.T()
    a = np.asarray(values, dtype=np.float32)
    return Image(t.TensorXf(a.reshape(-1), shape=a.shape), mode, exposure=2.0)


VALUES = [[[0.0, 0.25, 1.5], [0.5, -0.1, 0.02]]]     # 1 x 2 pixels


def test01_phong_display_is_clamped_without_gamma(tmp_path):
    img = make("phong", VALUES)
    assert img.numpy().shape == (1, 2, 3) and img.numpy().dtype == np.float32
    img.save(tmp_path / "a.png")
    px = np.asarray(PILImage.open(tmp_path / "a.png"))
    np.testing.assert_array_equal(px, [[[0, 64, 255], [128, 0, 5]]])


def test02_physical_display_applies_exposure_then_srgb(tmp_path):
    img = make("physical", VALUES)
    img.save(tmp_path / "b.png")
    px = np.asarray(PILImage.open(tmp_path / "b.png")).astype(float)
    want = np.round(srgb_encode(np.asarray(VALUES) * 2.0) * 255)
    np.testing.assert_array_equal(px, want)
    assert srgb_encode(np.array(0.5)) == pytest.approx(0.7354, abs=1e-4)


def test03_exr_holds_linear_values(tmp_path):
    import OpenEXR
    img = make("physical", VALUES)
    img.save(tmp_path / "c.exr")
    with OpenEXR.File(str(tmp_path / "c.exr")) as f:
        rgb = f.channels()["RGB"].pixels
    np.testing.assert_array_equal(rgb, np.asarray(VALUES, dtype=np.float32))


def test04_ppm_is_binary_p6(tmp_path):
    make("phong", VALUES).save(tmp_path / "d.ppm")
    data = (tmp_path / "d.ppm").read_bytes()
    assert data.startswith(b"P6\n2 1\n255\n")
    assert list(data[-6:]) == [0, 64, 255, 128, 0, 5]


def test05_unknown_extension_is_an_error(tmp_path):
    with pytest.raises(ValueError, match="unknown image extension"):
        make("phong", VALUES).save(tmp_path / "e.jpg2")
