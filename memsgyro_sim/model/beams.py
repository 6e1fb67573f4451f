"""Beam suspension: the 3-D Euler-Bernoulli frame element, seen from the body end.

A beam is clamped to the frame (node 1) and to the body (node 2). With node 1 fixed, the
load on the body end depends only on that end's displacement and rotation, through the
element's lower-right 6x6 block K22 (CALFEM beam3e; physics.md section 4). The block is
returned in device axes, ready to be applied at the body attachment point.
"""

import numpy as np

from memsgyro_sim.model.device import Beam, Material


def torsion_constant(a: float, b: float) -> float:
    """Saint-Venant torsion constant of an a x b rectangle (Roark, Table 10.1, case 4).

    J = a b^3 [1/3 - 0.21 (b/a) (1 - b^4 / (12 a^4))] with a >= b the full side lengths.
    """
    a, b = max(a, b), min(a, b)
    return a * b ** 3 * (1.0 / 3.0 - 0.21 * (b / a) * (1.0 - b ** 4 / (12.0 * a ** 4)))


def beam_end_stiffness(length: float, width: float, thickness: float,
                       material: Material) -> np.ndarray:
    """K22 in beam axes (x along the beam, y along the width, z along the thickness).

    Order u, v, w, theta_x, theta_y, theta_z (CALFEM beam3e, node-2 block):
    axial EA/L, bending 12EI/L^3 with the 6EI/L^2 coupling and 4EI/L, torsion GJ/L.
    Iz = t w^3 / 12 bends in y, Iy = w t^3 / 12 bends in z.
    """
    E, G, L = material.youngs_modulus, material.G, length
    A = width * thickness
    Iy = width * thickness ** 3 / 12.0
    Iz = thickness * width ** 3 / 12.0
    J = torsion_constant(width, thickness)
    K = np.zeros((6, 6))
    K[0, 0] = E * A / L
    K[1, 1] = 12 * E * Iz / L ** 3
    K[1, 5] = K[5, 1] = -6 * E * Iz / L ** 2
    K[2, 2] = 12 * E * Iy / L ** 3
    K[2, 4] = K[4, 2] = 6 * E * Iy / L ** 2
    K[3, 3] = G * J / L
    K[4, 4] = 4 * E * Iy / L
    K[5, 5] = 4 * E * Iz / L
    return K


def beam_stiffness_device_axes(beam: Beam, material: Material) -> np.ndarray:
    """K22 rotated into device axes: R^T K22 R with R = blockdiag(Lambda, Lambda)."""
    lam = beam.local_axes()
    R = np.zeros((6, 6))
    R[:3, :3] = lam
    R[3:, 3:] = lam
    K = beam_end_stiffness(beam.beam_length, beam.width, beam.thickness, material)
    return R.T @ K @ R
