"""Generate the project's own assets: textures and meshes with UV maps.

    python assets/make_assets.py          # rewrites the files next to this script

checker.png  8x8 checker, 256x256
brick.png    running-bond brick wall, 256x256
clockface.png  a wall-clock dial, 256x256
chair.ply    a procedurally modelled chair: seat, four legs, backrest and two
             back posts, each a box with its own UV chart (binary PLY,
             vertex x y z nx ny nz u v, faces as list uchar int)
clock.ply    a wall clock: a thin cylinder whose front disk maps the dial
             texture (u, v) = (x, y)/(2r) + 1/2
Deterministic: same files on every run.
"""
import os

import numpy as np
import trimesh
from PIL import Image, ImageDraw

HERE = os.path.dirname(os.path.abspath(__file__))


def checker(n=256, cells=8):
    i = (np.arange(n) * cells // n)
    c = (i[:, None] + i[None, :]) % 2
    img = np.where(c[..., None] == 0, [230, 230, 220], [40, 60, 110]).astype(np.uint8)
    return Image.fromarray(img)


def brick(n=256):
    rng = np.random.default_rng(7)
    img = np.zeros((n, n, 3), np.float64)
    img[:] = [200, 195, 185]                              # mortar
    rows, bw, bh, m = 8, 64, 32, 3
    for r in range(rows):
        off = (bw // 2) * (r % 2)
        for c in range(-1, n // bw + 1):
            x0, y0 = c * bw + off + m, r * bh + m
            col = np.array([150, 60, 40]) * rng.uniform(0.8, 1.15)
            img[y0:y0 + bh - 2 * m, max(x0, 0):max(0, min(x0 + bw - 2 * m, n))] = col
    noise = rng.normal(0, 6, (n, n, 1))
    return Image.fromarray(np.clip(img + noise, 0, 255).astype(np.uint8))


def clockface(n=256):
    im = Image.new("RGB", (n, n), (250, 248, 240))
    d = ImageDraw.Draw(im)
    c, r = n / 2, n / 2 - 4
    d.ellipse([c - r, c - r, c + r, c + r], outline=(30, 30, 30), width=6)
    for k in range(60):
        a = 2 * np.pi * k / 60
        r0 = r * (0.78 if k % 5 == 0 else 0.88)
        w = 6 if k % 5 == 0 else 2
        d.line([c + r0 * np.sin(a), c - r0 * np.cos(a), c + r * 0.95 * np.sin(a),
                c - r * 0.95 * np.cos(a)], fill=(20, 20, 20), width=w)
    for a, length, w, col in ((2 * np.pi * 10 / 12, 0.5, 8, (20, 20, 20)),
                              (2 * np.pi * 10 / 60, 0.75, 5, (20, 20, 20)),
                              (2 * np.pi * 40 / 60, 0.85, 2, (200, 30, 30))):
        d.line([c, c, c + r * length * np.sin(a), c - r * length * np.cos(a)], fill=col, width=w)
    d.ellipse([c - 7, c - 7, c + 7, c + 7], fill=(20, 20, 20))
    return im


def box(lo, hi):
    """A box as 6 faces x 4 vertices (split corners: flat normals, own UVs)."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    V, N, UV, F = [], [], [], []
    for axis in range(3):
        for side in (0, 1):
            u_ax, v_ax = [a for a in range(3) if a != axis]
            if side == 0:
                u_ax, v_ax = v_ax, u_ax                   # keep faces counter-clockwise outside
            n = np.zeros(3); n[axis] = 1 if side else -1
            base = len(V)
            for (a, b) in ((0, 0), (1, 0), (1, 1), (0, 1)):
                p = np.where(np.arange(3) == axis, hi if side else lo, 0.0)
                p[u_ax] = hi[u_ax] if a else lo[u_ax]
                p[v_ax] = hi[v_ax] if b else lo[v_ax]
                V.append(p); N.append(n); UV.append([a, b])
            F += [[base, base + 1, base + 2], [base, base + 2, base + 3]]
    return np.array(V), np.array(N), np.array(UV, float), np.array(F)


def merge(parts):
    V, N, UV, F = [], [], [], []
    off = 0
    for v, n, uv, f in parts:
        V.append(v); N.append(n); UV.append(uv); F.append(f + off)
        off += len(v)
    return np.concatenate(V), np.concatenate(N), np.concatenate(UV), np.concatenate(F)


def chair():
    s, t, h = 0.45, 0.04, 0.45          # seat size, thickness, seat height
    leg = 0.035
    parts = [box([-s / 2, h, -s / 2], [s / 2, h + t, s / 2])]
    for x in (-1, 1):
        for z in (-1, 1):
            cx, cz = x * (s / 2 - leg), z * (s / 2 - leg)
            top = h if z < 0 else h + 0.5            # back legs continue as back posts
            parts.append(box([cx - leg, 0, cz - leg], [cx + leg, top, cz + leg]))
    parts.append(box([-s / 2 + leg, h + 0.22, s / 2 - 2 * leg], [s / 2 - leg, h + 0.46, s / 2]))
    return merge(parts)


def clock(r=0.3, depth=0.05, seg=64):
    a = np.linspace(0, 2 * np.pi, seg, endpoint=False)
    ring = np.stack([r * np.cos(a), r * np.sin(a)], 1)
    V, N, UV, F = [], [], [], []
    # front disk (z = 0, normal -z: it faces a camera looking down +z)
    V.append([0, 0, 0]); N.append([0, 0, -1]); UV.append([0.5, 0.5])
    for x, y in ring:
        # texture x grows to the image right; seen from -z, image right is world -x
        V.append([x, y, 0]); N.append([0, 0, -1]); UV.append([0.5 - x / (2 * r), 0.5 + y / (2 * r)])
    for k in range(seg):
        F.append([0, 1 + (k + 1) % seg, 1 + k])
    # rim (smooth normals) and back disk, grey part of the texture's border
    base = len(V)
    for k, (x, y) in enumerate(ring):
        n = [x / r, y / r, 0]
        V += [[x, y, 0], [x, y, depth]]; N += [n, n]; UV += [[0.0, 0.0], [0.0, 0.0]]
    for k in range(seg):
        i0, i1 = base + 2 * k, base + 2 * ((k + 1) % seg)
        F += [[i0, i1, i1 + 1], [i0, i1 + 1, i0 + 1]]
    back = len(V)
    V.append([0, 0, depth]); N.append([0, 0, 1]); UV.append([0, 0])
    for x, y in ring:
        V.append([x, y, depth]); N.append([0, 0, 1]); UV.append([0, 0])
    for k in range(seg):
        F.append([back, back + 1 + k, back + 1 + (k + 1) % seg])
    return np.array(V, float), np.array(N, float), np.array(UV, float), np.array(F)


def write_ply(path, V, N, UV, F):
    vert = np.zeros(len(V), dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("nx", "<f4"),
                                   ("ny", "<f4"), ("nz", "<f4"), ("u", "<f4"), ("v", "<f4")])
    for k, name in enumerate("xyz"):
        vert[name] = V[:, k]
    for k, name in enumerate(("nx", "ny", "nz")):
        vert[name] = N[:, k]
    vert["u"], vert["v"] = UV[:, 0], UV[:, 1]
    face = np.zeros(len(F), dtype=[("n", "u1"), ("i", "<i4", (3,))])
    face["n"] = 3
    face["i"] = F
    header = (f"ply\nformat binary_little_endian 1.0\ncomment made by assets/make_assets.py\n"
              f"element vertex {len(V)}\n" +
              "".join(f"property float {p}\n" for p in ("x", "y", "z", "nx", "ny", "nz", "u", "v")) +
              f"element face {len(F)}\nproperty list uchar int vertex_indices\nend_header\n")
    with open(path, "wb") as f:
        f.write(header.encode("ascii"))
        f.write(vert.tobytes())
        f.write(face.tobytes())


def main():
    checker().save(os.path.join(HERE, "checker.png"))
    brick().save(os.path.join(HERE, "brick.png"))
    clockface().save(os.path.join(HERE, "clockface.png"))
    write_ply(os.path.join(HERE, "chair.ply"), *chair())
    write_ply(os.path.join(HERE, "clock.ply"), *clock())
    for name in ("chair.ply", "clock.ply"):
        m = trimesh.load(os.path.join(HERE, name), process=False)
        print(f"{name}: {len(m.vertices)} vertices, {len(m.faces)} triangles, watertight={m.is_watertight}")


if __name__ == "__main__":
    main()
