"""Exponentials and the noise integral from one eigendecomposition (`sim.spectral`).

References, independent of the module: e^{tL} by Taylor series with scaling and squaring
in numpy's long double (64-bit mantissa, ~1e-19; scipy's expm itself is off by up to
1.5e-12 here), the closed form e^{lam t} (I + t N + t^2 N^2 / 2) of a Jordan block, and
the Ornstein-Uhlenbeck variance q (1 - e^{-2 a h}) / (2 a) of dx = -a x dt + sqrt(q) dW;
Van Loan's block exponential (the fallback) for the noise integral of midos_gyro's L. The
damped oscillator's equipartition check is in test_thermal_noise.py. Tolerance 1e-12 of
the largest entry in the balanced units: the eigenbasis path is within cond(V) round-offs
for e^{tL} and cond(V)^2 for the integral, cond ~2 for midos_gyro (measured 1e-14 to
2e-13 and 1e-13).
"""

import numpy as np
import pytest

from memsgyro_sim.analysis.equilibrium import RateJacobian
from memsgyro_sim.sim import spectral
from memsgyro_sim.sim.gyro import GyroSimulator
from memsgyro_sim.sim.spectral import EXP_COND_LIMIT, Spectrum


def expm_long_double(A: np.ndarray) -> np.ndarray:
    """e^A in long double: 30 Taylor terms of A / 2^k with |A / 2^k| <= 1/2, squared k times."""
    A = A.astype(np.longdouble)
    norm = float(np.abs(A).sum(0).max())
    k = max(0, int(np.ceil(np.log2(norm * 2.0)))) if norm > 0 else 0
    A = A / np.longdouble(2) ** k
    E = term = np.eye(A.shape[0], dtype=np.longdouble)
    for j in range(1, 30):
        term = term @ A / j
        E = E + term
    for _ in range(k):
        E = E @ E
    return E


@pytest.fixture(scope='module', params=[(0.0, 0.0, 0.0), (1.0, 0.0, 0.0), (1.0, 1.0, 1.0),
                                        (10.0, 0.0, 0.0)])
def gyro_L(request):
    """midos_gyro's Lawson L at a frame rate (kinematic rows exact), and its step h."""
    sim = GyroSimulator('midos_gyro', noise=False)
    L = RateJacobian(sim.dyn, sim.response.y_eq, sim.response.volts)(request.param)
    L[:6] = np.c_[np.zeros((6, 6)), np.eye(6)]
    return L, sim.h


def test_exponentials_are_exact_at_the_stage_times(gyro_L):
    L, h = gyro_L
    spectrum = Spectrum(L)
    d = spectrum.d
    assert spectrum.cond < 10
    times = h * np.r_[0.0, 0.2, 0.3, 0.8, 8 / 9, 1.0, -0.2, -1.0, 3.0]
    for t, got in zip(times, spectrum.exp(times)):
        ref = expm_long_double(t * L / d[:, None] * d[None, :]).astype(float)
        err = np.abs(got / d[:, None] * d[None, :] - ref).max()
        assert err <= 1e-12 * np.abs(ref).max(), (t / h, err)


def test_a_defective_matrix_falls_back_to_expm():
    lam, t = -3.0, 0.7
    J = np.array([[lam, 1.0, 0.0], [0.0, lam, 1.0], [0.0, 0.0, lam]])
    spectrum = Spectrum(J)
    assert spectrum.cond > EXP_COND_LIMIT
    closed = np.exp(lam * t) * np.array([[1.0, t, t * t / 2], [0.0, 1.0, t], [0.0, 0.0, 1.0]])
    np.testing.assert_allclose(spectrum.exp([t])[0], closed, rtol=1e-14, atol=1e-15)


@pytest.mark.parametrize('a, h', [(1e-9, 1e-3), (2.0, 0.1), (1e4, 1.0)])
def test_noise_integral_is_the_ornstein_uhlenbeck_variance(a, h):
    q = 3.0
    L = np.diag([-a, -2 * a])                         # two independent processes
    got = Spectrum(L).noise_integral(np.diag([q, q]), h)
    expected = [q * -np.expm1(-2 * k * h) / (2 * k) for k in (a, 2 * a)]
    np.testing.assert_allclose(np.diag(got), expected, rtol=1e-13)
    assert got[0, 1] == pytest.approx(0.0, abs=1e-15 * max(expected))


def test_noise_integral_eigenbasis_and_van_loan_agree(gyro_L, monkeypatch):
    L, h = gyro_L
    rng = np.random.default_rng(3)
    spectrum = Spectrum(L)
    d = spectrum.d
    B = rng.standard_normal((12, 4)) * d[:, None]
    eig = spectrum.noise_integral(B @ B.T, h)
    monkeypatch.setattr(spectral, 'NOISE_COND_LIMIT', -1.0)   # the block-exponential path
    van_loan = spectrum.noise_integral(B @ B.T, h)
    assert np.abs((eig - van_loan) / np.outer(d, d)).max() <= 1e-12 * np.abs(
        van_loan / np.outer(d, d)).max()
