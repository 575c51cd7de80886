"""Row-wise arithmetic of (n, k) float64 numpy arrays, written per column,
for the edge terms' host sampling (tracer.diff.edges, shadow_edges).

numpy's reductions over a short last axis (``np.linalg.norm(x, axis=1)``,
``x.sum(axis=1)``, ``x.max(axis=1)``) and ``np.cross`` take 2-5 times the
time of the same operations written out column by column: 488,606 edge
samples of a faceted bunny at 64x64, 32 per pixel of edge length (every
crease is an edge), spent ~0.5 s a gradient in them. These give the same
results bit for bit: the same operations in the same order (numpy reduces
a short axis left to right; tests/diff/test_rowwise.py compares them on
random, signed-zero, infinite and NaN rows).
"""
import numpy as np


def norm(x):
    """The Euclidean length of each row (as np.linalg.norm(x, axis=1))."""
    return np.sqrt(total(x * x))


def total(x):
    """The sum of each row (as x.sum(axis=1), which starts from +0: a row
    of -0 sums to +0)."""
    s = x[:, 0] + 0.0
    for k in range(1, x.shape[1]):
        s += x[:, k]
    return s


def largest(x):
    """The maximum of each row (as x.max(axis=1): NaN wins)."""
    s = x[:, 0].copy()
    for k in range(1, x.shape[1]):
        np.maximum(s, x[:, k], out=s)
    return s


def cross(a, b):
    """Row-wise cross products of (n, 3) arrays (as np.cross(a, b))."""
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    out[..., 0] = a1 * b2 - a2 * b1
    out[..., 1] = a2 * b0 - a0 * b2
    out[..., 2] = a0 * b1 - a1 * b0
    return out
