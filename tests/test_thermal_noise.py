"""The Brownian state increment over a time step, against closed forms.

References, independent of the simulator: equipartition, <x^2> = k_B T / k and
<v^2> = k_B T / m for a damped oscillator in equilibrium with its thermal load at any
damping (critical damping too, where L is defective and `Spectrum` falls back to Van
Loan's block exponential), which the exact increment must keep stationary at every step
size, P = e^{hL} P e^{hL^T} + Q_d; fluctuation-dissipation, a damper C carries a load of two-sided
PSD 2 k_B T C; Newton-Euler for a load on a rigid body at rest.
"""

import numpy as np
import pytest
from scipy.linalg import expm

from memsgyro_sim.model.assembly import DeviceModel
from memsgyro_sim.model.device import load_device
from memsgyro_sim.model.dynamics import Dynamics
from memsgyro_sim.sim.spectral import Spectrum
from memsgyro_sim.sim.thermal_noise import (increment_covariance, increment_factor,
                                            input_matrix, load_directions)

KT = 1.380649e-23 * 300.0


@pytest.mark.parametrize('zeta, wh', [(1e-6, 0.1), (1e-6, 1.2), (0.05, 2.0), (1.0, 2.0),
                                      (10.0, 5.0)])
def test_increment_keeps_equipartition_at_any_step(zeta, wh):
    m, k = 1e-9, 100.0
    w = np.sqrt(k / m)
    c = 2 * zeta * m * w
    L = np.array([[0.0, 1.0], [-k / m, -c / m]])
    B = np.array([[0.0], [np.sqrt(2 * KT * c) / m]])
    h = wh / w
    P = np.diag([KT / k, KT / m])
    Phi = expm(L * h)
    s = np.sqrt(np.diag(P))
    expected = (P - Phi @ P @ Phi.T) / np.outer(s, s)
    got = increment_covariance(Spectrum(L), B, h) / np.outer(s, s)
    # The increment is ~4 zeta w h of P at high Q (4e-7 here), so P - Phi P Phi^T carries
    # the rounding of P (1e-16) magnified by ~1e7 relative to it: 1e-6 of the largest entry.
    np.testing.assert_allclose(got, expected, rtol=1e-6, atol=1e-6 * np.abs(expected).max())


def test_factor_reproduces_the_covariance_and_drops_noiseless_directions():
    rng = np.random.default_rng(0)
    scales = np.array([1e-12, 1e-9, 1e-6, 1.0, 1.0])  # positions and rates, as in a step
    A = scales[:4, None] * rng.standard_normal((4, 3))
    Q = np.zeros((5, 5))
    Q[:4, :4] = A @ A.T                            # rank 3, and a fifth state without noise
    G = increment_factor(Q, scales)
    assert G.shape == (5, 3)
    np.testing.assert_allclose(G @ G.T / np.outer(scales, scales), Q / np.outer(scales, scales),
                               atol=1e-12 * np.abs(Q / np.outer(scales, scales)).max())


def test_load_directions_sum_to_the_fluctuation_dissipation_psd():
    rng = np.random.default_rng(1)
    A = rng.standard_normal((6, 6))
    C = np.stack([A @ A.T * 1e-6, np.diag([1e-5, 0.0, 2e-5, 0.0, 0.0, 3e-9]), np.zeros((6, 6))])
    elements, vectors = load_directions(C, KT)
    assert list(elements) == [0] * 6 + [1] * 3
    for i in range(3):
        v = vectors[elements == i]
        np.testing.assert_allclose(v.T @ v, 2 * KT * C[i], rtol=1e-10,
                                   atol=1e-12 * 2 * KT * max(np.abs(C[i]).max(), 1e-30))


def test_input_matrix_is_newton_euler_at_rest():
    model = DeviceModel.from_device(load_device('midos_gyro'))
    dyn = Dynamics(model)
    i = model.element_names.index('film_under_mass')
    loads = np.eye(6)                              # unit force along x, y, z, torque about x, y, z
    B = input_matrix(dyn, np.zeros(12), np.zeros(len(model.source_names)), np.zeros(3),
                     np.full(6, i), loads)
    rho = model.el_rho[i]
    for k in range(6):
        force, torque = loads[k, :3], loads[k, 3:] + np.cross(rho, loads[k, :3])
        np.testing.assert_allclose(B[9:, k], force / model.mass, rtol=1e-12, atol=1e-30)
        np.testing.assert_allclose(B[6:9, k], np.linalg.solve(model.inertia, torque),
                                   rtol=1e-10, atol=1e-12 * np.abs(B[6:9]).max())
        assert not B[:6, k].any()
