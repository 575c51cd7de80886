"""tracer.diff.rowwise: the row-wise norm, sum, maximum and cross product give
numpy's results bit for bit (the edge terms' samples must not change with
the faster arithmetic)."""
import numpy as np
import pytest

from tracer.diff import rowwise as rows


def samples(k, seed):
    """Rows of every magnitude and sign, with signed zeros, infinities and
    NaNs mixed in."""
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(4000, k)) * 10.0 ** rng.integers(-300, 300, size=(4000, k))
    special = np.array([0.0, -0.0, np.inf, -np.inf, np.nan, 5e-324, -1e308, 1.0])
    pick = rng.random((4000, k)) < 0.1
    x[pick] = special[rng.integers(0, len(special), pick.sum())]
    return x


@pytest.mark.parametrize("k", [1, 2, 3, 5])
def test01_norm_sum_and_max_are_numpys_bit_for_bit(k):
    x = samples(k, k)
    with np.errstate(all="ignore"):
        for mine, theirs in ((rows.norm(x), np.linalg.norm(x, axis=1)),
                             (rows.total(x), x.sum(axis=1)),
                             (rows.largest(x), x.max(axis=1))):
            assert mine.dtype == theirs.dtype and mine.shape == theirs.shape
            assert np.array_equal(mine.view(np.uint64), theirs.view(np.uint64)) or \
                np.array_equal(mine, theirs, equal_nan=True) and \
                np.array_equal(np.signbit(mine), np.signbit(theirs))


def test02_cross_is_numpys_bit_for_bit():
    a, b = samples(3, 7), samples(3, 8)
    with np.errstate(all="ignore"):
        mine, theirs = rows.cross(a, b), np.cross(a, b)
        assert np.array_equal(mine, theirs, equal_nan=True)
        assert np.array_equal(np.signbit(mine), np.signbit(theirs))
        # one side a single row (broadcast), as the edge terms use it
        assert np.array_equal(rows.cross(a, b[:1]), np.cross(a, b[:1]), equal_nan=True)
