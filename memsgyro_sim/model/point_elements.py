"""Elastic and damping loads of the suspension and films, from the exact attachment kinematics.

Every beam, bushing and film is a 6x6 stiffness K and damping C (device axes) acting at a
body point rho (relative to the CG). The point's generalised deformation is
eps = [R rho + q - rho, phi], with phi the rotation vector of the body relative to the
frame (physics.md section 4: F2 = K22 (q2 - T q1) with the frame end fixed, co-rotational
update with the current rotation); the load on the body is -(K eps + C eps_dot) + noise,
its moment about the CG R rho x F + M (paper section 2.1: reaction torque r x F summed
at the CG).
"""

import numpy as np

from memsgyro_sim.jit import kernel
from memsgyro_sim.model.kinematics import cross, matvec

DENSE, UNDAMPED, DIAGONAL = 0, 1, 2


def element_kinds(K: np.ndarray, C: np.ndarray) -> np.ndarray:
    """Per element: DIAGONAL if K and C are diagonal (films), UNDAMPED if C is zero (beams),
    else DENSE; `element_load` skips the products with the zeros."""
    off = ~np.eye(6, dtype=bool)
    kinds = np.full(len(K), DENSE, np.int64)
    kinds[[not C[i].any() for i in range(len(C))]] = UNDAMPED
    kinds[[not (K[i][off].any() or C[i][off].any()) for i in range(len(K))]] = DIAGONAL
    return kinds


@kernel(inline=True)
def _row(M, i, r, v):
    """Row r of element i's 6x6 matrix M times the 6-tuple v."""
    return (M[i, r, 0] * v[0] + M[i, r, 1] * v[1] + M[i, r, 2] * v[2] + M[i, r, 3] * v[3]
            + M[i, r, 4] * v[4] + M[i, r, 5] * v[5])


@kernel(inline=True)
def _pick6(t, r):
    """t[r] for a 6-tuple and a run-time index r."""
    if r < 3:
        return t[0] if r == 0 else (t[1] if r == 1 else t[2])
    return t[3] if r == 3 else (t[4] if r == 4 else t[5])


@kernel(inline=True)
def _load(K, C, kind, noise, i, r, eps, rate):
    """Component r of element i's load noise - K eps - C eps_dot (eps, rate: 6-tuples)."""
    if kind == DIAGONAL:
        return noise[i, r] - K[i, r, r] * _pick6(eps, r) - C[i, r, r] * _pick6(rate, r)
    f = noise[i, r] - _row(K, i, r, eps)
    return f if kind == UNDAMPED else f - _row(C, i, r, rate)


@kernel(inline=True)
def element_load(R, phi, q, q_dot, omega_frame, rho, K, C, kinds, noise):
    """Total force and torque about the CG (frame axes) of all point elements.

    R is the rotation as rows (`kinematics.rotation_matrix`), omega_frame the body's
    angular velocity relative to the frame, in frame axes; noise[i] is element i's
    6-vector of random generalised load (zero without noise); kinds from `element_kinds`.
    Returns two 3-tuples.
    """
    F0 = F1 = F2 = T0 = T1 = T2 = 0.0
    for i in range(rho.shape[0]):
        r = (rho[i, 0], rho[i, 1], rho[i, 2])
        p = matvec(R, r)
        v = cross(omega_frame, p)
        eps = (p[0] + q[0] - r[0], p[1] + q[1] - r[1], p[2] + q[2] - r[2],
               phi[0], phi[1], phi[2])
        rate = (q_dot[0] + v[0], q_dot[1] + v[1], q_dot[2] + v[2],
                omega_frame[0], omega_frame[1], omega_frame[2])
        kind = kinds[i]
        f = (_load(K, C, kind, noise, i, 0, eps, rate), _load(K, C, kind, noise, i, 1, eps, rate),
             _load(K, C, kind, noise, i, 2, eps, rate))
        m = cross(p, f)
        F0 += f[0]
        F1 += f[1]
        F2 += f[2]
        T0 += m[0] + _load(K, C, kind, noise, i, 3, eps, rate)
        T1 += m[1] + _load(K, C, kind, noise, i, 4, eps, rate)
        T2 += m[2] + _load(K, C, kind, noise, i, 5, eps, rate)
    return (F0, F1, F2), (T0, T1, T2)
