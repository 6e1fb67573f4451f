"""Parallel-plate electrostatics integrated over each electrode with the local gap.

The paper's eq. (7), F = eps A V^2 / (2 d^2), uses the nominal gap; here the pressure
eps0 V^2 / (2 g^2) is integrated with Gauss-Legendre quadrature over the electrode using
the instantaneous local gap g of each quadrature point (physics.md section 6), so spring
softening, tilt torques and pull-in emerge. Fringing fields are neglected.
"""

import numpy as np

from memsgyro_sim.jit import kernel
from memsgyro_sim.model.device import AXES, FACE_GEOMETRY, Device, Electrode, face_plane

EPSILON_0 = 8.8541878128e-12  # F/m, CODATA 2018


class ElectrodePoints:
    """Quadrature points of every electrode, flattened into arrays for the kernel."""

    def __init__(self, device: Device, cg: np.ndarray):
        self.sources = device.source_names()
        rho, weight, axis, sign, gap, src, owner = [], [], [], [], [], [], []
        for k, el in enumerate(device.electrodes):
            pts, w = electrode_quadrature(device, el)
            n_axis, n_sign, _ = FACE_GEOMETRY[el.face]
            rho.append(pts - cg)
            weight.append(w)
            axis.append(np.full(len(w), n_axis))
            sign.append(np.full(len(w), n_sign))
            gap.append(np.full(len(w), el.gap))
            src.append(np.full(len(w), self.sources.index(el.source)))
            owner.append(np.full(len(w), k))
        cat = (lambda x, dt: np.concatenate(x).astype(dt) if x else np.zeros(0, dt))
        self.rho = np.concatenate(rho) if rho else np.zeros((0, 3))
        self.weight = cat(weight, float)
        self.axis = cat(axis, np.int64)
        self.sign = cat(sign, float)
        self.gap = cat(gap, float)
        self.source = cat(src, np.int64)
        self.electrode = cat(owner, np.int64)


def electrode_quadrature(device: Device, el: Electrode) -> tuple[np.ndarray, np.ndarray]:
    """Gauss-Legendre points (device coordinates) and area weights of one electrode."""
    n_axis, _, (a1, a2) = FACE_GEOMETRY[el.face]
    x, w = np.polynomial.legendre.leggauss(el.quadrature)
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


@kernel
def electrostatic_load(R, q, rho, weight, axis, sign, gap, source, volts, g_floor):
    """Force (frame axes) and torque about the CG (frame axes) of all electrodes.

    Each point's gap is its nominal gap minus its displacement towards the fixed plate,
    g = g0 - s (R rho + q - rho)_axis; its force s e_axis eps0 V^2 w / (2 g^2) pulls the
    body towards the plate. Gaps are floored at g_floor * g0 so the load stays finite; the
    caller detects contact with `min_gap_fraction`.
    """
    F = np.zeros(3)
    T = np.zeros(3)
    for j in range(weight.shape[0]):
        V = volts[source[j]]
        if V == 0.0:
            continue
        p = R @ rho[j]
        a = axis[j]
        g = gap[j] - sign[j] * (p[a] + q[a] - rho[j, a])
        if g < g_floor * gap[j]:
            g = g_floor * gap[j]
        f = sign[j] * 8.8541878128e-12 * V * V * weight[j] / (2.0 * g * g)
        F[a] += f
        # torque of f e_a applied at p (relative to the CG): p x (f e_a)
        if a == 0:
            T[1] += p[2] * f
            T[2] -= p[1] * f
        elif a == 1:
            T[0] -= p[2] * f
            T[2] += p[0] * f
        else:
            T[0] += p[1] * f
            T[1] -= p[0] * f
    return F, T


@kernel
def min_gap_fraction(R, q, rho, axis, sign, gap):
    """Smallest local gap over all quadrature points, as a fraction of its nominal gap."""
    out = np.inf
    for j in range(gap.shape[0]):
        p = R @ rho[j]
        a = axis[j]
        g = (gap[j] - sign[j] * (p[a] + q[a] - rho[j, a])) / gap[j]
        if g < out:
            out = g
    return out
