"""Rotation kinematics of the body relative to the frame: Cardan angles, B(theta), log map.

The paper's "classic Euler angles" (Wittenburg 1977, p. 19) are taken as the Cardan
(Bryan) x-y-z sequence, which is regular at theta = 0 where a MEMS proof mass lives:
A_Fm = Rx(theta1) Ry(theta2) Rz(theta3) maps body components to frame components, and the
angular velocity of the body relative to the frame, resolved in the body, is
omega = B(theta) theta_dot. The sequence is singular only at theta2 = +-pi/2.
"""

import numpy as np

from memsgyro_sim.jit import kernel


@kernel
def rotation_matrix(theta):
    """A_Fm = Rx(t1) Ry(t2) Rz(t3), body -> frame (Wittenburg 1977, Cardan angles)."""
    c1, s1 = np.cos(theta[0]), np.sin(theta[0])
    c2, s2 = np.cos(theta[1]), np.sin(theta[1])
    c3, s3 = np.cos(theta[2]), np.sin(theta[2])
    R = np.empty((3, 3))
    R[0, 0] = c2 * c3
    R[0, 1] = -c2 * s3
    R[0, 2] = s2
    R[1, 0] = c1 * s3 + s1 * s2 * c3
    R[1, 1] = c1 * c3 - s1 * s2 * s3
    R[1, 2] = -s1 * c2
    R[2, 0] = s1 * s3 - c1 * s2 * c3
    R[2, 1] = s1 * c3 + c1 * s2 * s3
    R[2, 2] = c1 * c2
    return R


@kernel
def body_rate(theta, theta_dot):
    """omega = B(theta) theta_dot, body axes; B = [Rz'Ry'e1, Rz'e2, e3] (Wittenburg 1977)."""
    c2, s2 = np.cos(theta[1]), np.sin(theta[1])
    c3, s3 = np.cos(theta[2]), np.sin(theta[2])
    w = np.empty(3)
    w[0] = c2 * c3 * theta_dot[0] + s3 * theta_dot[1]
    w[1] = -c2 * s3 * theta_dot[0] + c3 * theta_dot[1]
    w[2] = s2 * theta_dot[0] + theta_dot[2]
    return w


@kernel
def body_rate_bias(theta, theta_dot):
    """dB/dt theta_dot: the part of d(omega)/dt not proportional to theta_ddot."""
    c2, s2 = np.cos(theta[1]), np.sin(theta[1])
    c3, s3 = np.cos(theta[2]), np.sin(theta[2])
    d1, d2, d3 = theta_dot[0], theta_dot[1], theta_dot[2]
    v = np.empty(3)
    v[0] = (-s2 * c3 * d2 - c2 * s3 * d3) * d1 + c3 * d3 * d2
    v[1] = (s2 * s3 * d2 - c2 * c3 * d3) * d1 - s3 * d3 * d2
    v[2] = c2 * d2 * d1
    return v


@kernel
def solve_body_rate(theta, v):
    """theta_ddot-like solve of B(theta) x = v (closed form; singular at cos(theta2) = 0)."""
    c2, s2 = np.cos(theta[1]), np.sin(theta[1])
    c3, s3 = np.cos(theta[2]), np.sin(theta[2])
    x = np.empty(3)
    x[0] = (c3 * v[0] - s3 * v[1]) / c2
    x[1] = s3 * v[0] + c3 * v[1]
    x[2] = v[2] - s2 * x[0]
    return x


@kernel
def rotation_vector(R):
    """Rotation vector phi with exp([phi]x) = R (log map on SO(3); series near 0 and pi)."""
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    c = 0.5 * (tr - 1.0)
    if c > 1.0:
        c = 1.0
    if c < -1.0:
        c = -1.0
    angle = np.arccos(c)
    v = np.empty(3)
    v[0] = 0.5 * (R[2, 1] - R[1, 2])
    v[1] = 0.5 * (R[0, 2] - R[2, 0])
    v[2] = 0.5 * (R[1, 0] - R[0, 1])
    if angle < 1e-4:
        # angle / sin(angle) = 1 + angle^2 / 6 + O(angle^4)
        f = 1.0 + angle * angle / 6.0
    elif angle < np.pi - 1e-6:
        f = angle / np.sin(angle)
    else:
        # Near pi: axis from the symmetric part.
        B = (R + R.T) * 0.5
        k = np.argmax(np.array([B[0, 0], B[1, 1], B[2, 2]]))
        axis = B[:, k] - (c) * np.eye(3)[:, k]
        axis = axis / np.sqrt(np.sum(axis * axis))
        return axis * angle
    return v * f


@kernel
def cross(a, b):
    """a x b for 3-vectors."""
    out = np.empty(3)
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]
    return out
