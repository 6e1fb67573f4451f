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
from memsgyro_sim.model.kinematics import cross


@kernel
def element_load(R, phi, q, q_dot, omega_frame, rho, K, C, noise):
    """Total force and torque about the CG (frame axes) of all point elements.

    omega_frame is the body's angular velocity relative to the frame, in frame axes;
    noise[i] is element i's 6-vector of random generalised load (zero without noise).
    """
    F = np.zeros(3)
    T = np.zeros(3)
    eps = np.empty(6)
    rate = np.empty(6)
    for i in range(rho.shape[0]):
        p = R @ rho[i]
        v = cross(omega_frame, p)
        for k in range(3):
            eps[k] = p[k] + q[k] - rho[i, k]
            eps[k + 3] = phi[k]
            rate[k] = q_dot[k] + v[k]
            rate[k + 3] = omega_frame[k]
        f = noise[i] - K[i] @ eps - C[i] @ rate
        F += f[:3]
        T += cross(p, f[:3]) + f[3:]
    return F, T
