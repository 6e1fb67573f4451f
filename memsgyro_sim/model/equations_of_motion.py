"""The paper's equations of motion A(X) Xdd = B(X, Xd, loads) for the body in a moving frame.

State y = [theta1, theta2, theta3, x, y, z, and their rates]; theta are Cardan angles of
the body relative to the frame, (x, y, z) the CG displacement from rest, in frame axes.

Translation, resolved in the frame (physics.md section 6; the printed eq. 3a drops m and
the centripetal term):  m (a_F + r_dd + 2 W x r_d + G x r + W x (W x r)) = F.
Rotation, resolved in the body:  I dOm/dt + Om x (I Om) = T, with
Om = A_mF W + B theta_d and dOm/dt = A_mF G - omega x (A_mF W) + B theta_dd + Bdot theta_d.
Here W, G are the frame's absolute angular velocity and acceleration (frame axes).
"""

import numpy as np

from memsgyro_sim.jit import kernel
from memsgyro_sim.model.electrostatics import electrostatic_load
from memsgyro_sim.model.kinematics import (body_rate, body_rate_bias, cross, rotation_matrix,
                                           rotation_vector, solve_body_rate)
from memsgyro_sim.model.point_elements import element_load


@kernel
def generalized_loads(y, el_rho, el_K, el_C, el_noise, q_rho, q_w, q_axis, q_sign, q_gap,
                      q_src, volts, g_floor):
    """External force (frame axes) and torque about the CG (body axes) on the body."""
    theta, q, theta_d, q_d = y[0:3], y[3:6], y[6:9], y[9:12]
    R = rotation_matrix(theta)
    omega_frame = R @ body_rate(theta, theta_d)
    F, T = element_load(R, rotation_vector(R), q, q_d, omega_frame, el_rho, el_K, el_C,
                        el_noise)
    Fe, Te = electrostatic_load(R, q, q_rho, q_w, q_axis, q_sign, q_gap, q_src, volts,
                                g_floor)
    return F + Fe, R.T @ (T + Te)


@kernel
def state_derivative(y, mass, inertia, inertia_inv, cg, a_frame, w_frame, g_frame, force,
                     torque_body):
    """dy/dt from the loads: solves A(X) Xdd = B in closed form (A block-diagonal)."""
    theta, q, theta_d, q_d = y[0:3], y[3:6], y[6:9], y[9:12]
    R = rotation_matrix(theta)
    r = cg + q
    q_dd = (force / mass - a_frame - 2.0 * cross(w_frame, q_d) - cross(g_frame, r)
            - cross(w_frame, cross(w_frame, r)))
    w_body = R.T @ w_frame
    omega = body_rate(theta, theta_d)
    om = w_body + omega
    rhs = (torque_body - cross(om, inertia @ om)
           - inertia @ (R.T @ g_frame - cross(omega, w_body) + body_rate_bias(theta, theta_d)))
    theta_dd = solve_body_rate(theta, inertia_inv @ rhs)
    out = np.empty(12)
    out[0:3] = theta_d
    out[3:6] = q_d
    out[6:9] = theta_dd
    out[9:12] = q_dd
    return out


@kernel
def rhs(y, mass, inertia, inertia_inv, cg, el_rho, el_K, el_C, el_noise, q_rho, q_w, q_axis,
        q_sign, q_gap, q_src, g_floor, volts, a_frame, w_frame, g_frame):
    """The full right-hand side: loads from the state, then the equations of motion."""
    F, T = generalized_loads(y, el_rho, el_K, el_C, el_noise, q_rho, q_w, q_axis, q_sign,
                             q_gap, q_src, volts, g_floor)
    return state_derivative(y, mass, inertia, inertia_inv, cg, a_frame, w_frame, g_frame, F, T)
