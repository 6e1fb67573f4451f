"""Exponentials and the noise integral from one eigendecomposition (`sim.spectral`).

References, independent of the module: scipy's expm (scaling and squaring), the closed
form e^{lam t} (I + t N) of a Jordan block, and the Ornstein-Uhlenbeck variance
q (1 - e^{-2 a h}) / (2 a) of dx = -a x dt + sqrt(q) dW. The damped oscillator's
equipartition check is in test_thermal_noise.py. Tolerances: the eigenbasis path is
within cond(V) round-offs (cond ~2 for midos_gyro's balanced L), asserted 1e-12 relative
to the largest entry; the fallback is expm itself.
"""

import numpy as np
import pytest
from scipy.linalg import expm

from memsgyro_sim.analysis.equilibrium import RateJacobian
from memsgyro_sim.sim.gyro import GyroSimulator
from memsgyro_sim.sim.spectral import COND_LIMIT, Spectrum


@pytest.fixture(scope='module')
def gyro_L():
    """midos_gyro's Lawson L at 1 rad/s about each axis (kinematic rows exact), and h."""
    sim = GyroSimulator('midos_gyro', noise=False)
    L = RateJacobian(sim.dyn, sim.response.y_eq, sim.response.volts)(np.ones(3))
    L[:6] = np.c_[np.zeros((6, 6)), np.eye(6)]
    return L, sim.h


def test_exponentials_match_expm_at_the_stage_times(gyro_L):
    L, h = gyro_L
    spectrum = Spectrum(L)
    assert spectrum.diagonal and spectrum.cond < 100
    times = h * np.r_[0.0, 0.2, 0.3, 0.8, 8 / 9, 1.0, -0.2, -1.0, 3.0]
    for t, got in zip(times, spectrum.exp(times)):
        ref = expm(t * L)
        # entries span metres to radians per second: compare in each entry's row/column
        # scale, i.e. relative to the largest entry of the balanced matrix
        d = spectrum.d
        err = np.abs((got - ref) / d[:, None] * d[None, :]).max()
        assert err <= 1e-12 * np.abs(ref / d[:, None] * d[None, :]).max(), t


def test_a_defective_matrix_falls_back_to_expm():
    lam, t = -3.0, 0.7
    J = np.array([[lam, 1.0, 0.0], [0.0, lam, 1.0], [0.0, 0.0, lam]])
    spectrum = Spectrum(J)
    assert not spectrum.diagonal and spectrum.cond > COND_LIMIT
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


def test_noise_integral_eigenbasis_and_van_loan_agree(gyro_L):
    L, h = gyro_L
    rng = np.random.default_rng(3)
    spectrum = Spectrum(L)
    B = rng.standard_normal((12, 4)) * spectrum.d[:, None]
    eig = spectrum.noise_integral(B @ B.T, h)
    spectrum.diagonal = False                         # force the block-exponential path
    van_loan = spectrum.noise_integral(B @ B.T, h)
    d = spectrum.d
    assert np.abs((eig - van_loan) / np.outer(d, d)).max() <= 1e-12 * np.abs(
        van_loan / np.outer(d, d)).max()
