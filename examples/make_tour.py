"""Writes examples/tour.ipynb: a tour of tracer in a notebook (render,
numpy, parameters, a derivative, AOVs), built with nbformat so that the
notebook is generated, never edited by hand. tests/test_tour.py runs the
notebook at a small size with nbclient and checks it is what this script
writes.

    python examples/make_tour.py [--out examples/tour.ipynb]
"""
import argparse
import os

HERE = os.path.dirname(os.path.abspath(__file__))

CELLS = [
    ("markdown", """# A tour of tracer

tracer is a Whitted ray tracer JIT-compiled with Dr.Jit. This notebook renders
a scene, treats the image as a numpy array, changes scene parameters, takes a
derivative and writes AOVs. Run it from the repository root (the scene paths
are relative to it)."""),
    ("code", """WIDTH, HEIGHT = 320, 240          # the test runs the notebook smaller
OUT = "out/tour\""""),
    ("code", """import os
import numpy as np
import drjit as dr
import tracer

scene = tracer.load_scene("scenes/05_blinn_phong.json", width=WIDTH, height=HEIGHT)
image = tracer.render(scene)
image                               # an Image shows itself (its display values)"""),
    ("markdown", """An `Image` is a numpy citizen: `np.asarray(image)` (or `image.numpy()`) is
a copy of the (H, W, 3) float32 linear values, and `tracer.Image.from_numpy` makes
an image of any such array."""),
    ("code", """pixels = np.asarray(image)
print(pixels.shape, pixels.dtype, f"mean {pixels.mean():.4f}")
tracer.Image.from_numpy(pixels[:, ::-1])      # mirrored"""),
    ("markdown", """## Parameters

`tracer.traverse` lists every value of the scene: its type, current value and
which integrators differentiate it."""),
    ("code", """params = tracer.traverse(scene)
print("\\n".join(str(params).splitlines()[:14]))
print(f"... {len(params)} parameters")"""),
    ("code", """params["scene.shapes[0].material.diffusecolor"] = [0.2, 0.4, 0.9]
params["scene.lightsources[0].intensity"] = [1.0, 0.9, 0.7]
params.update()                                 # the same kernel renders the new values
blue = tracer.render(scene)
tracer.Image.from_numpy(np.concatenate([np.asarray(image), np.asarray(blue)], axis=1))"""),
    ("markdown", """## A derivative

A Dr.Jit value with gradients enabled, rendered, then differentiated in
forward mode: how each pixel changes with the red channel of the sphere's
colour."""),
    ("code", """t = tracer.T()
c = t.Array3f(0.2, 0.4, 0.9)
dr.enable_grad(c)
params["scene.shapes[0].material.diffusecolor"] = c
params.update()
img = tracer.render(scene)
dr.set_grad(c, t.Array3f(1, 0, 0))
grad = dr.forward_to(img.tensor).numpy()
print(f"largest d(pixel)/d(red): {grad.max():.4f}")
tracer.Image.from_numpy(np.abs(grad) / max(grad.max(), 1e-9))"""),
    ("markdown", """## AOVs and files

`render_aov` gives what the camera rays hit; `save_aov` writes it (floats as
EXR, normals and shape ids as PNG colours), `load_image` reads images back."""),
    ("code", """os.makedirs(OUT, exist_ok=True)
normal = tracer.render_aov(scene, "normal")
tracer.save_aov(normal, f"{OUT}/normal.png", name="normal")
tracer.save_aov("depth", f"{OUT}/depth.exr", scene=scene)
tracer.save_aov("shape", f"{OUT}/shape.png", scene=scene)
blue.save(f"{OUT}/blue.png")
back = tracer.load_image(f"{OUT}/blue.png")
print(back, "same bytes:", bool((back.to_uint8() == blue.to_uint8()).all()))
tracer.load_image(f"{OUT}/normal.png")"""),
]


def build():
    """The notebook (an nbformat NotebookNode, not executed)."""
    import nbformat
    nb = nbformat.v4.new_notebook()
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3",
                                 "language": "python"}
    nb.metadata["language_info"] = {"name": "python"}
    for i, (kind, src) in enumerate(CELLS):
        make = nbformat.v4.new_code_cell if kind == "code" else nbformat.v4.new_markdown_cell
        cell = make(src)
        cell["id"] = f"cell{i:02d}"            # stable ids: the file only changes with CELLS
        if kind == "code" and src.startswith("WIDTH"):
            cell.metadata["tags"] = ["parameters"]
        nb.cells.append(cell)
    return nb


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=os.path.join(HERE, "tour.ipynb"), help="notebook to write")
    args = ap.parse_args()
    import nbformat
    nbformat.write(build(), args.out)
    print(f"wrote {args.out} ({len(CELLS)} cells)")


if __name__ == "__main__":
    main()
