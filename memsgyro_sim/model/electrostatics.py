"""Parallel-plate electrostatics integrated over each electrode with the local gap.

The paper's eq. (7), F = eps A V^2 / (2 d^2), uses the nominal gap; here the pressure
eps0 V^2 / (2 g^2) is integrated with Gauss-Legendre quadrature over the electrode using
the instantaneous local gap g of each quadrature point (physics.md section 6), so spring
softening, tilt torques and pull-in emerge. Fringing fields are neglected.

The body is rigid, so the gap is affine over an electrode, g = g_c (1 - alpha xi - beta eta)
in coordinates xi, eta in [-1, 1] across it, and the integrands 1/g^2 and xi/g^2 are
analytic with their nearest singularity at distance 1/tau, tau = max(|alpha| / (1 - |beta|),
|beta| / (1 - |alpha|)). An n x n Gauss-Legendre rule converges like rho^(-2n) with
rho = 1/tau + sqrt(1/tau^2 - 1) (Trefethen 2008, SIAM Rev. 50:67, Thm 4.5), so at the
small tilts of normal operation two or three points per direction integrate to round-off.
Each evaluation uses the smallest order n (up to the electrode's `quadrature`) whose
tabulated limit `TAU_LIMITS[n]` covers tau: the limit at which n points integrate both
integrands of the 1-D worst case (1 - tau x)^-2 to ROUNDOFF relative (computed in
extended precision by `gauss_tau_limits`). Near contact the electrode's own order is used.
"""

import numpy as np

from memsgyro_sim.jit import kernel
from memsgyro_sim.model.device import AXES, FACE_GEOMETRY, Device, Electrode, face_plane
from memsgyro_sim.model.kinematics import matvec, pick

EPSILON_0 = 8.8541878128e-12  # F/m, CODATA 2018
ADAPTIVE_ORDERS = 12          # rules n = 1..12 are kept for the adaptive choice
ROUNDOFF = 2e-17              # target relative error of an adaptive rule (eps / 5)


def gauss_tau_limits(n_max: int = ADAPTIVE_ORDERS, target: float = ROUNDOFF) -> np.ndarray:
    """limits[n]: the largest tau at which n-point Gauss-Legendre integrates (1 - tau x)^-2
    and x (1 - tau x)^-2 over [-1, 1] to `target` relative to the first integral.

    The rule's error, from (1 - tau x)^-2 = sum_k (k + 1) tau^k x^k, is
    sum_k (k + 1) tau^k d_k (and with d_{k+1} for the moment), d_k = G_n[x^k] - int x^k
    (zero for k < 2n, all of one sign beyond), so it grows with tau: bisection.
    """
    out = np.zeros(n_max + 1)
    k = np.arange(400)
    for n in range(1, n_max + 1):
        x, w = np.polynomial.legendre.leggauss(n)
        d = np.array([np.sum(w * x ** j) - (2.0 / (j + 1) if j % 2 == 0 else 0.0)
                      for j in range(k.size + 1)])
        d[:2 * n] = 0.0

        def error(tau):
            t = (k + 1) * tau ** k
            return max(abs(np.sum(t * d[:-1])), abs(np.sum(t * d[1:]))) * (1 - tau * tau) / 2

        lo, hi = 0.0, 0.9
        for _ in range(80):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if error(mid) <= target else (lo, mid)
        out[n] = lo
    return out


TAU_LIMITS = gauss_tau_limits()


class ElectrodePoints:
    """Every electrode's Gauss-Legendre rules, flattened into arrays for the kernels.

    Per electrode e: normal axis, sign, nominal gap, source index, centre (relative to the
    CG), in-plane axes and half-widths, its own order q_e, and rule_start[e, n], the first
    point of its n x n rule (n = 1..min(q_e, ADAPTIVE_ORDERS), and n = q_e) in rho_t (3, N)
    (points relative to the CG) and weight (N,) (areas).
    """

    def __init__(self, device: Device, cg: np.ndarray):
        self.sources = device.source_names()
        els = device.electrodes
        m = len(els)
        self.axis = np.zeros(m, np.int64)
        self.sign = np.zeros(m)
        self.gap = np.zeros(m)
        self.source = np.zeros(m, np.int64)
        self.center = np.zeros((m, 3))
        self.plane_axes = np.zeros((m, 2), np.int64)
        self.half = np.zeros((m, 2))
        self.order = np.zeros(m, np.int64)
        q_max = max([el.quadrature for el in els], default=1)
        self.rule_start = np.zeros((m, q_max + 1), np.int64)
        pts, wts, count = [], [], 0
        for k, el in enumerate(els):
            n_axis, n_sign, (a1, a2) = FACE_GEOMETRY[el.face]
            self.axis[k], self.sign[k], self.gap[k] = n_axis, n_sign, el.gap
            self.source[k] = self.sources.index(el.source)
            self.plane_axes[k] = AXES[a1], AXES[a2]
            (l1, h1), (l2, h2) = el.extent[a1], el.extent[a2]
            self.half[k] = 0.5 * (h1 - l1), 0.5 * (h2 - l2)
            self.center[k, AXES[a1]], self.center[k, AXES[a2]] = 0.5 * (h1 + l1), 0.5 * (h2 + l2)
            self.center[k, n_axis] = face_plane(device.body, el.face)
            self.center[k] -= cg
            self.order[k] = el.quadrature
            for n in sorted(set(range(1, min(el.quadrature, ADAPTIVE_ORDERS) + 1))
                            | {el.quadrature}):
                p, w = electrode_quadrature(device, el, n)
                self.rule_start[k, n] = count
                pts.append(p - cg)
                wts.append(w)
                count += len(w)
        self.rho_t = np.ascontiguousarray(np.concatenate(pts).T) if pts else np.zeros((3, 0))
        self.weight = np.concatenate(wts) if wts else np.zeros(0)
        self.tau_limits = TAU_LIMITS.copy()

    @property
    def kernel_args(self) -> tuple:
        """The arrays `electrostatic_load` and `min_gap_fraction` take, in order."""
        return (self.axis, self.sign, self.gap, self.source, self.center, self.plane_axes,
                self.half, self.order, self.rule_start, self.rho_t, self.weight,
                self.tau_limits)


def electrode_quadrature(device: Device, el: Electrode,
                         n: int) -> tuple[np.ndarray, np.ndarray]:
    """n x n Gauss-Legendre points (device coordinates) and area weights of one electrode."""
    n_axis, _, (a1, a2) = FACE_GEOMETRY[el.face]
    x, w = np.polynomial.legendre.leggauss(n)
    (l1, h1), (l2, h2) = el.extent[a1], el.extent[a2]
    u = 0.5 * (h1 + l1) + 0.5 * (h1 - l1) * x
    v = 0.5 * (h2 + l2) + 0.5 * (h2 - l2) * x
    uu, vv = np.meshgrid(u, v, indexing='ij')
    ww = np.outer(w, w) * 0.25 * (h1 - l1) * (h2 - l2)
    pts = np.zeros((uu.size, 3))
    pts[:, AXES[a1]] = uu.ravel()
    pts[:, AXES[a2]] = vv.ravel()
    pts[:, n_axis] = face_plane(device.body, el.face)
    return pts, ww.ravel()


@kernel(inline=True)
def gap_plane(R, q, a, sign, gap):
    """Coefficients (c0, cx, cy, cz) of one electrode's local gap g = c0 + c . rho.

    A body point rho (relative to the CG) moves to R rho + q; its gap is the nominal gap
    minus its displacement towards the fixed plate, g = g0 - s (R rho + q - rho)_a, affine
    in rho for the rigid body.
    """
    row = pick(R, a)
    return (gap - sign * pick(q, a), -sign * (row[0] - (1.0 if a == 0 else 0.0)),
            -sign * (row[1] - (1.0 if a == 1 else 0.0)),
            -sign * (row[2] - (1.0 if a == 2 else 0.0)))


@kernel(inline=True)
def gap_shape(c, center, axes, half):
    """(g_c, d1, d2): an electrode's gap at its centre (3-tuple) and the changes to its
    edges along its in-plane axes (2-tuples of indices, half-widths),
    g = g_c + d1 xi + d2 eta over xi, eta in [-1, 1]."""
    g_c = c[0] + c[1] * center[0] + c[2] * center[1] + c[3] * center[2]
    slope = (c[1], c[2], c[3])
    return g_c, pick(slope, axes[0]) * half[0], pick(slope, axes[1]) * half[1]


@kernel(inline=True)
def electrostatic_load(R, q, electrodes, volts, g_floor):
    """Force and torque about the CG (frame axes, two 3-tuples) of all electrodes.

    Each quadrature point j with local gap g_j (`gap_plane`) carries the force
    s e_a eps0 V^2 w_j / (2 g_j^2), pulling the body towards the plate; its moment about
    the CG is (R rho_j) x that force, so an electrode's torque is (R sum_j f_j rho_j) x e_a.
    The rule's order follows the tilt (module docstring). Gaps are floored at g_floor * g0
    so the load stays finite; the caller detects contact with `min_gap_fraction`.
    `electrodes` is `ElectrodePoints.kernel_args`.
    """
    (axis, sign, gap, source, center, plane_axes, half, order, rule_start, rho_t, weight,
     tau_limits) = electrodes
    F0 = F1 = F2 = T0 = T1 = T2 = 0.0
    for e in range(axis.shape[0]):
        V = volts[source[e]]
        if V == 0.0:
            continue
        a = axis[e]
        c = gap_plane(R, q, a, sign[e], gap[e])
        g_c, d1, d2 = gap_shape(c, (center[e, 0], center[e, 1], center[e, 2]),
                               (plane_axes[e, 0], plane_axes[e, 1]), (half[e, 0], half[e, 1]))
        n = order[e]
        e1, e2 = abs(d1), abs(d2)
        if g_c - e1 - e2 > 0.0:     # tau = max(e1 / (g_c - e2), e2 / (g_c - e1)) <= limit
            for k in range(1, min(n, tau_limits.shape[0] - 1) + 1):
                if e1 <= tau_limits[k] * (g_c - e2) and e2 <= tau_limits[k] * (g_c - e1):
                    n = k
                    break
        floor = g_floor * gap[e]
        s0 = sx = sy = sz = 0.0
        j0 = rule_start[e, n]
        for j in range(j0, j0 + n * n):
            x, y, z = rho_t[0, j], rho_t[1, j], rho_t[2, j]
            g = c[0] + c[1] * x + c[2] * y + c[3] * z
            if g < floor:
                g = floor
            f = weight[j] / (g * g)
            s0 += f
            sx += f * x
            sy += f * y
            sz += f * z
        k = sign[e] * EPSILON_0 * V * V / 2.0
        p = matvec(R, (k * sx, k * sy, k * sz))
        # force k s0 e_a at the moment arm p: torque p x e_a
        if a == 0:
            F0 += k * s0
            T1 += p[2]
            T2 -= p[1]
        elif a == 1:
            F1 += k * s0
            T0 -= p[2]
            T2 += p[0]
        else:
            F2 += k * s0
            T0 += p[1]
            T1 -= p[0]
    return (F0, F1, F2), (T0, T1, T2)


@kernel(inline=True)
def min_gap_fraction(R, q, electrodes):
    """Smallest local gap over all electrodes, as a fraction of the nominal gap.

    The gap is affine over an electrode, so its minimum is at a corner, g_c - |d1| - |d2|.
    """
    axis, sign, gap, center, plane_axes, half = (electrodes[0], electrodes[1], electrodes[2],
                                                 electrodes[4], electrodes[5], electrodes[6])
    out = np.inf
    for e in range(axis.shape[0]):
        c = gap_plane(R, q, axis[e], sign[e], gap[e])
        g_c, d1, d2 = gap_shape(c, (center[e, 0], center[e, 1], center[e, 2]),
                               (plane_axes[e, 0], plane_axes[e, 1]), (half[e, 0], half[e, 1]))
        out = min(out, (g_c - abs(d1) - abs(d2)) / gap[e])
    return out
