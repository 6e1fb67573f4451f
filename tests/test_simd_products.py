"""`simd_products.column_products` against numpy's matrix products.

Every (K, R) the callers use (12 x 12, 6 x 12, 12 x 6 whole; 6 x 6, 3 x 6, 6 x 3 halves;
K x 12 for the stage sums and the Brownian increment G z) and odd sizes that need every
vector width (R = 7: 4 + 2 + 1), with offsets into larger arrays, a scale factor, both
the set and the accumulate form, and K both as a constant (unrolled) and at run time (a
loop; K = 0 included). The only difference allowed is the order of the additions: 1e-14
relative to the sum of the terms' magnitudes (K <= 12 terms, each rounded at 1.1e-16)."""

import numpy as np
import pytest
from numba import njit
from numba.core.errors import TypingError

from memsgyro_sim.sim.simd_products import column_products, lane_chunks

SIZES = [(12, 12), (6, 12), (12, 6), (6, 6), (3, 6), (6, 3), (1, 12), (5, 7), (2, 1),
         (0, 12)]


def _kernel(K, R, add, constant_k):
    """A compiled caller with R, add (and K if constant_k) as constants."""
    ns = {}
    k = K if constant_k else 'K'
    exec(f'def f(M, m0, K, x, x0, alpha, out, o0):\n'
         f'    column_products(M, m0, {k}, {R}, x, x0, alpha, out, o0, {add})\n',
         {'column_products': column_products}, ns)
    return njit(ns['f'])


@pytest.mark.parametrize('K,R', SIZES)
@pytest.mark.parametrize('add', [False, True])
@pytest.mark.parametrize('constant_k', [True, False])
def test_column_products_match_numpy(K, R, add, constant_k):
    rng = np.random.default_rng(K * 100 + R)
    m0, x0, o0, alpha = 5, 3, 2, -0.7
    M = rng.standard_normal(m0 + K * R + 4)
    x = rng.standard_normal(x0 + K + 2)
    out = rng.standard_normal(o0 + R + 3)
    cols = M[m0:m0 + K * R].reshape(K, R)            # cols[k] multiplies x[x0 + k]
    expect = out.copy()
    expect[o0:o0 + R] = (out[o0:o0 + R] if add else 0.0) + alpha * (x[x0:x0 + K] @ cols)
    _kernel(K, R, add, constant_k)(M, m0, K, x, x0, alpha, out, o0)
    scale = np.abs(alpha) * (np.abs(x[x0:x0 + K]) @ np.abs(cols)) + np.abs(expect[o0:o0 + R])
    assert np.all(np.abs(out[o0:o0 + R] - expect[o0:o0 + R]) <= 1e-14 * scale)
    # nothing outside out[o0:o0 + R] is touched
    assert np.array_equal(out[:o0], expect[:o0]) and np.array_equal(out[o0 + R:],
                                                                      expect[o0 + R:])


def test_lane_chunks_cover_every_entry_once():
    for n in range(1, 14):
        chunks = lane_chunks(n)
        covered = [start + i for start, width in chunks for i in range(width)]
        assert covered == list(range(n))
        assert all(w <= 4 for _, w in chunks)


def test_column_length_must_be_a_constant():
    @njit
    def f(M, x, out, R):
        column_products(M, 0, 4, R, x, 0, 1.0, out, 0, False)

    with pytest.raises(TypingError):
        f(np.ones(16), np.ones(4), np.zeros(4), 4)


def test_read_only_output_is_rejected_and_integer_scale_accepted():
    @njit
    def f(M, x, out, alpha):
        column_products(M, 0, 2, 3, x, 0, alpha, out, 0, True)

    out = np.zeros(3)
    f(np.arange(6.0), np.ones(2), out, 2)            # an integer alpha, as h may be
    assert np.array_equal(out, 2 * (np.arange(3.0) + np.arange(3.0, 6.0)))
    read_only = np.zeros(3)
    read_only.flags.writeable = False
    with pytest.raises(TypingError):
        f(np.arange(6.0), np.ones(2), read_only, 1.0)
    assert not read_only.any()
