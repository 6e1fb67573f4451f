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
def _times(M, i, v):
    """Element i's 6x6 matrix M times the 6-tuple v."""
    return (M[i, 0, 0] * v[0] + M[i, 0, 1] * v[1] + M[i, 0, 2] * v[2] + M[i, 0, 3] * v[3]
            + M[i, 0, 4] * v[4] + M[i, 0, 5] * v[5],
            M[i, 1, 0] * v[0] + M[i, 1, 1] * v[1] + M[i, 1, 2] * v[2] + M[i, 1, 3] * v[3]
            + M[i, 1, 4] * v[4] + M[i, 1, 5] * v[5],
            M[i, 2, 0] * v[0] + M[i, 2, 1] * v[1] + M[i, 2, 2] * v[2] + M[i, 2, 3] * v[3]
            + M[i, 2, 4] * v[4] + M[i, 2, 5] * v[5],
            M[i, 3, 0] * v[0] + M[i, 3, 1] * v[1] + M[i, 3, 2] * v[2] + M[i, 3, 3] * v[3]
            + M[i, 3, 4] * v[4] + M[i, 3, 5] * v[5],
            M[i, 4, 0] * v[0] + M[i, 4, 1] * v[1] + M[i, 4, 2] * v[2] + M[i, 4, 3] * v[3]
            + M[i, 4, 4] * v[4] + M[i, 4, 5] * v[5],
            M[i, 5, 0] * v[0] + M[i, 5, 1] * v[1] + M[i, 5, 2] * v[2] + M[i, 5, 3] * v[3]
            + M[i, 5, 4] * v[4] + M[i, 5, 5] * v[5])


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
        eps = (p[0] + q[0] - r[0], p[1] + q[1] - r[1], p[2] + q[2] - r[2],
               phi[0], phi[1], phi[2])
        kind = kinds[i]
        if kind == UNDAMPED:
            d = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
            k = _times(K, i, eps)
        else:
            v = cross(omega_frame, p)
            rate = (q_dot[0] + v[0], q_dot[1] + v[1], q_dot[2] + v[2],
                    omega_frame[0], omega_frame[1], omega_frame[2])
            if kind == DIAGONAL:
                k = (K[i, 0, 0] * eps[0], K[i, 1, 1] * eps[1], K[i, 2, 2] * eps[2],
                     K[i, 3, 3] * eps[3], K[i, 4, 4] * eps[4], K[i, 5, 5] * eps[5])
                d = (C[i, 0, 0] * rate[0], C[i, 1, 1] * rate[1], C[i, 2, 2] * rate[2],
                     C[i, 3, 3] * rate[3], C[i, 4, 4] * rate[4], C[i, 5, 5] * rate[5])
            else:
                k = _times(K, i, eps)
                d = _times(C, i, rate)
        # f = noise - K eps - C eps_dot
        f0 = noise[i, 0] - k[0] - d[0]
        f1 = noise[i, 1] - k[1] - d[1]
        f2 = noise[i, 2] - k[2] - d[2]
        m = cross(p, (f0, f1, f2))
        F0 += f0
        F1 += f1
        F2 += f2
        T0 += m[0] + noise[i, 3] - k[3] - d[3]
        T1 += m[1] + noise[i, 4] - k[4] - d[4]
        T2 += m[2] + noise[i, 5] - k[5] - d[5]
    return (F0, F1, F2), (T0, T1, T2)
