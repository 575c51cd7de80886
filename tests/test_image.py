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


def test06_numpy_is_a_copy_and_asarray_follows_the_numpy2_protocol(tmp_path):
    img = make("phong", VALUES)
    a = img.numpy()
    a *= 0                                          # the caller's copy, not the image
    assert img.numpy().max() == pytest.approx(1.5)
    img.save(tmp_path / "a.png")
    assert np.asarray(PILImage.open(tmp_path / "a.png")).max() == 255
    b = np.asarray(img)
    assert b.shape == (1, 2, 3) and b.dtype == np.float32
    np.testing.assert_array_equal(b, np.asarray(VALUES, dtype=np.float32))
    b[:] = 7                                        # also a copy
    assert img.numpy().max() == pytest.approx(1.5)
    assert np.asarray(img, dtype=np.float64).dtype == np.float64
    view = np.asarray(img, copy=False)              # no copy: read-only
    assert not view.flags.writeable
    with pytest.raises(ValueError, match="without a copy"):
        np.asarray(img, dtype=np.float64, copy=False)


def test07_repr_png_shows_display_values_and_downsamples_large_images():
    import io
    img = make("physical", VALUES)
    png = PILImage.open(io.BytesIO(img._repr_png_()))
    np.testing.assert_array_equal(np.asarray(png), img.to_uint8())
    big = np.zeros((300, 2100, 3), np.float32)
    big[:, :700] = 1.0                              # left third white
    im = Image.from_numpy(big)
    px = np.asarray(PILImage.open(io.BytesIO(im._repr_png_())))
    assert px.shape == (100, 700, 3)                # factor ceil(2100 / 1024) = 3
    assert px[:, :233].min() == 255 and px[:, 234:].max() == 0
    # a pixel straddling the edge would be grey: box means, not point samples
    edge = np.zeros((4, 1030, 3), np.float32)
    edge[:, 0] = 1.0
    px = np.asarray(PILImage.open(io.BytesIO(Image.from_numpy(edge)._repr_png_())))
    assert px.shape == (2, 515, 3) and px[0, 0, 0] == 128


def test08_from_numpy_checks_its_arguments():
    img = Image.from_numpy(np.full((2, 3, 3), 0.5), mode="physical", exposure=2)
    assert img.shape == (2, 3, 3) and img.mode == "physical" and img.exposure == 2.0
    with pytest.raises(ValueError, match=r"shape \(H, W, 3\).*\(2, 3\)"):
        Image.from_numpy(np.zeros((2, 3)))
    with pytest.raises(ValueError, match="finite"):
        Image.from_numpy(np.full((1, 1, 3), np.nan))
    with pytest.raises(ValueError, match="mode must be one of"):
        Image.from_numpy(np.zeros((1, 1, 3)), mode="hdr")
    with pytest.raises(ValueError, match="exposure must be a number > 0"):
        Image.from_numpy(np.zeros((1, 1, 3)), exposure=0)


@pytest.mark.parametrize("ext", [".png", ".ppm"])
def test09_load_image_of_8bit_files_gives_display_values_or_physical_radiance(tmp_path, ext):
    img = make("physical", VALUES)                  # exposure 2
    p = img.save(tmp_path / ("a" + ext))
    back = tracer.load_image(p)                     # phong: the file's bytes / 255
    assert back.mode == "phong"
    np.testing.assert_array_equal(back.to_uint8(), img.to_uint8())
    np.testing.assert_allclose(back.numpy(), img.to_uint8() / 255.0, atol=1e-7)
    lin = tracer.load_image(p, mode="physical", exposure=2.0)
    np.testing.assert_array_equal(lin.to_uint8(), img.to_uint8())     # same bytes again
    want = np.clip(np.asarray(VALUES, np.float32), 0, 0.5)            # what the PNG could show
    np.testing.assert_allclose(lin.numpy(), want, atol=0.01)
    lin.save(tmp_path / ("b" + ext))
    assert (tmp_path / ("b" + ext)).read_bytes() == (tmp_path / ("a" + ext)).read_bytes()


def test10_load_image_of_exr_gives_linear_values_and_bad_files_are_named(tmp_path):
    img = make("physical", VALUES)
    back = tracer.load_image(img.save(tmp_path / "c.exr"))
    assert back.mode == "physical"
    np.testing.assert_array_equal(back.numpy(), img.numpy())
    with pytest.raises(ValueError, match=r"cannot load .*unknown image extension '\.jpg'"):
        tracer.load_image(tmp_path / "c.jpg")
    with pytest.raises(OSError):
        tracer.load_image(tmp_path / "missing.png")


def test11_save_aov_writes_floats_as_exr_and_colours_as_png(tmp_path):
    import OpenEXR
    from conftest import scene_dict
    scene = tracer.scene_from_dict(scene_dict([
        {"type": "sphere", "center": [-0.6, 0, 0], "radius": 0.5, "material": {}},
        {"type": "sphere", "center": [0.6, 0, 0], "radius": 0.5, "material": {}}],
        width=16, height=12))
    depth = tracer.render_aov(scene, "depth")
    p = tracer.save_aov("depth", tmp_path / "d.exr", scene=scene)
    with OpenEXR.File(p) as f:
        z = f.channels()["Z"].pixels
    np.testing.assert_array_equal(z, depth[..., 0].astype(np.float32))    # inf on misses kept
    assert np.isinf(z).any() and np.isfinite(z).any()
    n = tracer.render_aov(scene, "normal")
    tracer.save_aov(n, tmp_path / "n.png", name="normal")
    px = np.asarray(PILImage.open(tmp_path / "n.png")).astype(float)
    hit = np.isfinite(depth[..., 0])
    np.testing.assert_allclose(px[hit] / 255, n[hit] * 0.5 + 0.5, atol=0.5 / 255 + 1e-6)
    assert px[~hit].max() == 0                                             # misses black
    tracer.save_aov("shape", tmp_path / "s.png", scene=scene)
    px = np.asarray(PILImage.open(tmp_path / "s.png"))
    ids = tracer.render_aov(scene, "shape")[..., 0]
    from tracer.image import SHAPE_PALETTE
    for k in (0, 1):
        assert (px[ids == k] == SHAPE_PALETTE[k]).all()
    assert px[ids < 0].max() == 0
    with pytest.raises(ValueError, match=r"unknown depth AOV extension '\.png' \(use \.exr\)"):
        tracer.save_aov("depth", tmp_path / "d.png", scene=scene)
    with pytest.raises(ValueError, match=r"use \.png or \.exr"):
        tracer.save_aov(n, tmp_path / "n.jpg", name="normal")
    with pytest.raises(ValueError, match=r"\(H, W, 3\)"):
        tracer.save_aov(depth, tmp_path / "n.png", name="normal")
    with pytest.raises(ValueError, match="name must be the AOV"):
        tracer.save_aov(n, tmp_path / "n.png")
    with pytest.raises(ValueError, match="needs scene="):
        tracer.save_aov("normal", tmp_path / "n.png")
    assert not (tmp_path / "d.png").exists() and not (tmp_path / "n.jpg").exists()
