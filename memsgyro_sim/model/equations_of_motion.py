"""The paper's equations of motion A(X) Xdd = B(X, Xd, loads) for the body in a moving frame.

State y = [theta1, theta2, theta3, x, y, z, and their rates]; theta are Cardan angles of
the body relative to the frame, (x, y, z) the CG displacement from rest, in frame axes.

Translation, resolved in the frame (physics.md section 6; the printed eq. 3a drops m and
the centripetal term):  m (a_F + r_dd + 2 W x r_d + G x r + W x (W x r)) = F.
Rotation, resolved in the body:  I dOm/dt + Om x (I Om) = T, with
Om = A_mF W + B theta_d and dOm/dt = A_mF G - omega x (A_mF W) + B theta_dd + Bdot theta_d.
Here W, G are the frame's absolute angular velocity and acceleration (frame axes).

The device enters as one tuple `dev` of arrays in the order DEVICE_ARRAYS
(`Dynamics.kernel_args` builds it). The kernels allocate nothing: they run four to six
times per integrator step.
"""

from memsgyro_sim.jit import kernel
from memsgyro_sim.model.electrostatics import electrostatic_load, min_gap_fraction
from memsgyro_sim.model.kinematics import (body_rate, body_rate_bias, cardan_trig, cross,
                                           matvec, matvec_t, rotation_matrix,
                                           rotation_vector, solve_body_rate)
from memsgyro_sim.model.point_elements import element_load

# Order of the entries of `dev`: body, point elements (with `point_elements.element_kinds`),
# the electrodes' tuple (ElectrodePoints.kernel_args) and the gap floor of the
# electrostatic load.
DEVICE_ARRAYS = ('mass', 'inertia', 'inertia_inv', 'cg', 'el_rho', 'el_K', 'el_C', 'el_kind',
                 'electrodes', 'g_floor')


@kernel(inline=True)
def _vec3(y, i):
    """(y[i], y[i + 1], y[i + 2]) without an array view."""
    return (y[i], y[i + 1], y[i + 2])


@kernel(inline=True)
def _loads(y, cs, R, dev, noise, volts):
    """generalized_loads with the angles' trigonometry cs and rotation R given."""
    q = _vec3(y, 3)
    omega_frame = matvec(R, body_rate(cs, _vec3(y, 6)))
    F, T = element_load(R, rotation_vector(R), q, _vec3(y, 9), omega_frame, dev[4], dev[5],
                        dev[6], dev[7], noise)
    Fe, Te = electrostatic_load(R, q, dev[8], volts, dev[9])
    return ((F[0] + Fe[0], F[1] + Fe[1], F[2] + Fe[2]),
            matvec_t(R, (T[0] + Te[0], T[1] + Te[1], T[2] + Te[2])))


@kernel(inline=True)
def generalized_loads(y, dev, noise, volts):
    """External force (frame axes) and torque about the CG (body axes) on the body."""
    cs = cardan_trig(_vec3(y, 0))
    return _loads(y, cs, rotation_matrix(cs), dev, noise, volts)


@kernel(inline=True)
def _state_derivative(y, cs, R, dev, a_frame, w_frame, g_frame, force, torque_body, out):
    """dy/dt from the loads into out: solves A(X) Xdd = B in closed form (A block-diagonal)."""
    mass, inertia, inertia_inv, cg = dev[0], dev[1], dev[2], dev[3]
    theta_d, q_d = _vec3(y, 6), _vec3(y, 9)
    w_frame, g_frame = _vec3(w_frame, 0), _vec3(g_frame, 0)
    r = (cg[0] + y[3], cg[1] + y[4], cg[2] + y[5])
    cor = cross(w_frame, q_d)
    eul = cross(g_frame, r)
    cen = cross(w_frame, cross(w_frame, r))
    w_body = matvec_t(R, w_frame)
    omega = body_rate(cs, theta_d)
    om = (w_body[0] + omega[0], w_body[1] + omega[1], w_body[2] + omega[2])
    gyro = cross(om, matvec(inertia, om))
    g_body = matvec_t(R, g_frame)
    transport = cross(omega, w_body)
    bias = body_rate_bias(cs, theta_d)
    ang = matvec(inertia, (g_body[0] - transport[0] + bias[0], g_body[1] - transport[1]
                           + bias[1], g_body[2] - transport[2] + bias[2]))
    theta_dd = solve_body_rate(cs, matvec(inertia_inv, (
        torque_body[0] - gyro[0] - ang[0], torque_body[1] - gyro[1] - ang[1],
        torque_body[2] - gyro[2] - ang[2])))
    for k in range(6):
        out[k] = y[6 + k]
    out[6], out[7], out[8] = theta_dd
    out[9] = force[0] / mass - a_frame[0] - 2.0 * cor[0] - eul[0] - cen[0]
    out[10] = force[1] / mass - a_frame[1] - 2.0 * cor[1] - eul[1] - cen[1]
    out[11] = force[2] / mass - a_frame[2] - 2.0 * cor[2] - eul[2] - cen[2]


@kernel(inline=True)
def rhs(y, dev, noise, volts, a_frame, w_frame, g_frame, out):
    """The full right-hand side into out: loads from the state, then the equations of motion."""
    cs = cardan_trig(_vec3(y, 0))
    R = rotation_matrix(cs)
    F, T = _loads(y, cs, R, dev, noise, volts)
    _state_derivative(y, cs, R, dev, a_frame, w_frame, g_frame, F, T, out)


@kernel(inline=True)
def gap_fraction(y, dev):
    """Smallest electrode gap over its nominal value (inf without electrodes)."""
    R = rotation_matrix(cardan_trig(_vec3(y, 0)))
    return min_gap_fraction(R, _vec3(y, 3), dev[8])
