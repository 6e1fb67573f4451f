"""Thermomechanical (Brownian) noise of the dampers, and its exact effect over a time step.

Fluctuation-dissipation (Nyquist 1928; Callen & Welton 1951, Phys. Rev. 83:34): a damper
C_i carries a white random load of two-sided power spectral density 2 k_B T C_i (one-sided
4 k_B T C_i). Held constant over each integrator step h, such a load would be a zero-order
hold, whose power falls as (sin(pi f h) / (pi f h))^2: 12 % low at the drive frequency at
5 steps per drive period. Instead the state increment the load causes over a step is drawn
exactly for the linearised dynamics dx = L x dt + B dW: Gaussian, zero mean, covariance
Q_d = int_0^h e^{sL} B B^T e^{sL^T} ds (Van Loan 1978, "Computing integrals involving the
matrix exponential", IEEE Trans. Autom. Control 23:395; here from L's eigenbasis,
`spectral`), added to the state after the step.
"""

from __future__ import annotations

import numpy as np

from memsgyro_sim.sim.spectral import Spectrum

# Eigen-directions of Q_d (in state-scaled units) below this fraction of the largest
# carry no noise (a degree of freedom without damping).
RANK_TOL = 1e-14


def load_directions(el_C: np.ndarray, kT: float) -> tuple[np.ndarray, np.ndarray]:
    """(element index (m,), load vector (m, 6)): independent unit-intensity white loads whose
    sum v v^T over an element is its two-sided load PSD 2 k_B T C_i (from the eigenvectors
    of the symmetric part of C_i; fluctuation-dissipation)."""
    elements, vectors = [], []
    for i, C in enumerate(el_C):
        lam, vec = np.linalg.eigh(0.5 * (C + C.T))
        for k in np.flatnonzero(lam > 0):
            elements.append(i)
            vectors.append(vec[:, k] * np.sqrt(2.0 * kT * lam[k]))
    return np.array(elements, np.int64), np.array(vectors, float).reshape(-1, 6)


def input_matrix(dyn, y, volts, w_frame, elements, vectors) -> np.ndarray:
    """(12, m): dy/dt per unit of each load direction at the state y (the right-hand side
    is affine in the element loads, so the difference is exact)."""
    f0 = dyn(y, volts, w_frame=w_frame)
    B = np.zeros((12, len(elements)))
    for k, (i, v) in enumerate(zip(elements, vectors)):
        load = dyn.zero_noise.copy()
        load[i] = v
        B[:, k] = dyn(y, volts, w_frame=w_frame, noise=load) - f0
    return B


def increment_covariance(spectrum: Spectrum, B: np.ndarray, h: float) -> np.ndarray:
    """Q_d = int_0^h e^{sL} B B^T e^{sL^T} ds for L = spectrum.L (`Spectrum.noise_integral`;
    the gyro passes the Lawson step's, so the increment is exact for the L it propagates)."""
    n = spectrum.L.shape[0]
    if B.shape[1] == 0:                              # no damper carries noise
        return np.zeros((n, n))
    return spectrum.noise_integral(B @ B.T, h)


def increment_factor(Q: np.ndarray, scales: np.ndarray) -> np.ndarray:
    """G (n, r) with G G^T = Q, r the number of directions that carry noise; factored in
    units of the states' typical magnitudes (positions and rates differ by ~1/h)."""
    d = np.asarray(scales, float)
    lam, V = np.linalg.eigh(Q / np.outer(d, d))
    keep = lam > RANK_TOL * max(lam.max(), 0.0)
    return d[:, None] * V[:, keep] * np.sqrt(lam[keep])
