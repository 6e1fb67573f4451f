"""Rotation kinematics of the body relative to the frame: Cardan angles, B(theta), log map.

The paper's "classic Euler angles" (Wittenburg 1977, p. 19) are taken as the Cardan
(Bryan) x-y-z sequence, which is regular at theta = 0 where a MEMS proof mass lives:
A_Fm = Rx(theta1) Ry(theta2) Rz(theta3) maps body components to frame components, and the
angular velocity of the body relative to the frame, resolved in the body, is
omega = B(theta) theta_dot. The sequence is singular only at theta2 = +-pi/2.

The kernels run inside the integrator's inner loop, so they allocate nothing: 3-vectors
are tuples, the rotation matrix a tuple of its three rows, and everything that needs the
angles takes their cosines and sines `cardan_trig(theta)`, computed once per evaluation.
Tuples are only indexed by constants (`pick` for a run-time index): numba's run-time tuple
indexing copies the tuple and costs tens of nanoseconds.
"""

import numpy as np

from memsgyro_sim.jit import kernel


SMALL_ANGLE = 1e-2    # rad: below it `_cos_sin` sums the Taylor series (exact to round-off)


@kernel(inline=True)
def _cos_sin(x):
    """(cos x, sin x); for |x| < SMALL_ANGLE the Taylor series to x^8 and x^7, whose first
    omitted terms are below 3e-27 and 3e-22 |x| (a MEMS proof mass always tilts less)."""
    if abs(x) >= SMALL_ANGLE:
        return np.cos(x), np.sin(x)
    x2 = x * x
    return (1.0 - x2 * (0.5 - x2 * (1.0 / 24 - x2 * (1.0 / 720 - x2 / 40320))),
            x * (1.0 - x2 * (1.0 / 6 - x2 * (1.0 / 120 - x2 / 5040))))


@kernel(inline=True)
def cardan_trig(theta):
    """(cos t1, sin t1, cos t2, sin t2, cos t3, sin t3)."""
    c1, s1 = _cos_sin(theta[0])
    c2, s2 = _cos_sin(theta[1])
    c3, s3 = _cos_sin(theta[2])
    return (c1, s1, c2, s2, c3, s3)


@kernel(inline=True)
def rotation_matrix(cs):
    """A_Fm = Rx(t1) Ry(t2) Rz(t3), body -> frame, as rows (Wittenburg 1977, Cardan angles)."""
    c1, s1, c2, s2, c3, s3 = cs
    return ((c2 * c3, -c2 * s3, s2),
            (c1 * s3 + s1 * s2 * c3, c1 * c3 - s1 * s2 * s3, -s1 * c2),
            (s1 * s3 - c1 * s2 * c3, s1 * c3 + c1 * s2 * s3, c1 * c2))


@kernel(inline=True)
def body_rate(cs, theta_dot):
    """omega = B(theta) theta_dot, body axes; B = [Rz'Ry'e1, Rz'e2, e3] (Wittenburg 1977)."""
    c2, s2, c3, s3 = cs[2], cs[3], cs[4], cs[5]
    return (c2 * c3 * theta_dot[0] + s3 * theta_dot[1],
            -c2 * s3 * theta_dot[0] + c3 * theta_dot[1],
            s2 * theta_dot[0] + theta_dot[2])


@kernel(inline=True)
def body_rate_bias(cs, theta_dot):
    """dB/dt theta_dot: the part of d(omega)/dt not proportional to theta_ddot."""
    c2, s2, c3, s3 = cs[2], cs[3], cs[4], cs[5]
    d1, d2, d3 = theta_dot[0], theta_dot[1], theta_dot[2]
    return ((-s2 * c3 * d2 - c2 * s3 * d3) * d1 + c3 * d3 * d2,
            (s2 * s3 * d2 - c2 * c3 * d3) * d1 - s3 * d3 * d2,
            c2 * d2 * d1)


@kernel(inline=True)
def solve_body_rate(cs, v):
    """theta_ddot-like solve of B(theta) x = v (closed form; singular at cos(theta2) = 0)."""
    c2, s2, c3, s3 = cs[2], cs[3], cs[4], cs[5]
    x0 = (c3 * v[0] - s3 * v[1]) / c2
    return (x0, s3 * v[0] + c3 * v[1], v[2] - s2 * x0)


@kernel(inline=True)
def rotation_vector(R):
    """Rotation vector phi with exp([phi]x) = R (log map on SO(3); series near 0 and pi)."""
    # v = sin(angle) * axis, from the skew part of R.
    v = (0.5 * (R[2][1] - R[1][2]), 0.5 * (R[0][2] - R[2][0]), 0.5 * (R[1][0] - R[0][1]))
    c = 0.5 * (R[0][0] + R[1][1] + R[2][2] - 1.0)
    s2 = v[0] * v[0] + v[1] * v[1] + v[2] * v[2]
    if c > 0.0 and s2 < 1e-8:
        # angle < 1e-4: angle / sin(angle) = 1 + angle^2 / 6 + O(angle^4), angle^2 = s2 +
        # O(s2^2); the error is below 1e-17.
        f = 1.0 + s2 / 6.0
        return (f * v[0], f * v[1], f * v[2])
    c = min(max(c, -1.0), 1.0)
    angle = np.arccos(c)
    if angle < np.pi - 1e-6:
        f = angle / np.sin(angle)
        return (f * v[0], f * v[1], f * v[2])
    # Near pi: the axis is the column of (R + R^T) / 2 - c 1 with the largest diagonal.
    d = (R[0][0], R[1][1], R[2][2])
    k = 0 if d[0] >= d[1] and d[0] >= d[2] else (1 if d[1] >= d[2] else 2)
    a = (0.5 * (R[0][k] + R[k][0]) - (c if k == 0 else 0.0),
         0.5 * (R[1][k] + R[k][1]) - (c if k == 1 else 0.0),
         0.5 * (R[2][k] + R[k][2]) - (c if k == 2 else 0.0))
    s = angle / np.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])
    return (a[0] * s, a[1] * s, a[2] * s)


@kernel(inline=True)
def pick(t, i):
    """t[i] for a 3-tuple and a run-time index i in 0..2."""
    return t[0] if i == 0 else (t[1] if i == 1 else t[2])


@kernel(inline=True)
def cross(a, b):
    """a x b for 3-vectors."""
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


@kernel(inline=True)
def matvec(R, v):
    """R v for a 3x3 R given as rows."""
    return (R[0][0] * v[0] + R[0][1] * v[1] + R[0][2] * v[2],
            R[1][0] * v[0] + R[1][1] * v[1] + R[1][2] * v[2],
            R[2][0] * v[0] + R[2][1] * v[1] + R[2][2] * v[2])


@kernel(inline=True)
def matvec_t(R, v):
    """R^T v for a 3x3 R given as rows."""
    return (R[0][0] * v[0] + R[1][0] * v[1] + R[2][0] * v[2],
            R[0][1] * v[0] + R[1][1] * v[1] + R[2][1] * v[2],
            R[0][2] * v[0] + R[1][2] * v[1] + R[2][2] * v[2])
