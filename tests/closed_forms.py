"""Closed-form stiffness and mass of midos_gyro-like devices, from the YAML numbers alone.

A test reference independent of the simulator (physics.md section 4): rigid-body mass and
inertia of an extruded rectangle, and per beam of length L, width w, thickness t:

- z and y, the beam tips guided: k = 12 E I / L^3, I = w t^3 / 12 (z) or t w^3 / 12 (y);
- x, axial: k = E A / L;
- theta1, torsion about the beam axis: k = G J / L, J of a rectangle from Roark Table 10.1
  in its half-side form (the simulator uses the full-side form);
- theta2 and theta3, rocking: the tip of a beam whose body end sits a distance a from the
  CG both rotates (phi) and moves (-a phi); the clamped-end block [[12, -6L], [-6L, 4L^2]]
  EI/L^3 gives k = (EI/L)(4 + 12 a/L + 12 a^2/L^2).

These hold for two mirror-image beams along x attached at the CG's height on the x axis
through it (`check_configuration`): under that mirror z and y are even and theta2 and
theta3 odd, so each pair decouples exactly (the beams' 6EI/L^2 tip moments and the r x F
moments of their tip forces cancel between the two beams) and the guided 12EI/L^3 is
exact for z and y, with no coupling correction.
"""

import math

import numpy as np

DOFS = ('theta1', 'theta2', 'theta3', 'x', 'y', 'z')


def roark_J(a, b):
    """Roark Table 10.1, rectangle with half sides a >= b (physics.md section 4).

    J = a b^3 [16/3 - 3.36 (b/a) (1 - b^4 / (12 a^4))]
    """
    a, b = max(a, b), min(a, b)
    return a * b ** 3 * (16 / 3 - 3.36 * (b / a) * (1 - b ** 4 / (12 * a ** 4)))


def rigid_body(data):
    """(mass [kg], CG [m], principal inertias [kg m^2]) of the extruded rectangle body."""
    body = data['body']
    (x0, x1), (y0, y1) = body['outline']['rectangle']['x'], body['outline']['rectangle']['y']
    lx, ly, t = x1 - x0, y1 - y0, body['thickness']
    m = body['density'] * lx * ly * t
    cg = np.array([(x0 + x1) / 2, (y0 + y1) / 2, body.get('z_bottom', 0.0) + t / 2])
    # Cuboid about its centre: I_xx = m (Ly^2 + t^2) / 12 and cyclically.
    inertia = m / 12 * np.array([ly ** 2 + t ** 2, lx ** 2 + t ** 2, lx ** 2 + ly ** 2])
    return m, cg, inertia


def check_configuration(data, cg):
    """The closed forms' assumptions: two mirror-image beams along x at the CG's height."""
    left, right = sorted(data['beams'], key=lambda b: b['body_point'][0])
    for b in (left, right):
        for p in (b['frame_point'], b['body_point']):
            assert p[1] == cg[1] and p[2] == cg[2], 'beam off the x axis through the CG'
    mirror = np.array([-1.0, 1.0, 1.0])
    assert np.allclose(np.multiply(left['frame_point'], mirror), right['frame_point'])
    assert np.allclose(np.multiply(left['body_point'], mirror), right['body_point'])
    for k in ('width', 'thickness', 'material'):
        assert left[k] == right[k]
    assert not any(k in b for b in (left, right) for k in ('width_direction', 'axis'))
    assert not data.get('bushings')


def stiffness_and_inertia(data):
    """({dof: stiffness [N/m or N m/rad]}, {dof: mass or inertia}) of the whole suspension."""
    m, cg, inertia = rigid_body(data)
    check_configuration(data, cg)
    k = dict.fromkeys(DOFS, 0.0)
    for b in data['beams']:
        mat = data['materials'][b['material']]
        E = mat['youngs_modulus']
        G = E / (2 * (1 + mat['poisson_ratio']))             # isotropic G = E / (2 (1 + nu))
        L = math.dist(b['frame_point'], b['body_point'])
        w, t = b['width'], b['thickness']
        a = abs(b['body_point'][0] - cg[0])                  # body end to CG, along the beam
        i_bend_z, i_bend_y = w * t ** 3 / 12, t * w ** 3 / 12
        k['z'] += 12 * E * i_bend_z / L ** 3
        k['y'] += 12 * E * i_bend_y / L ** 3
        k['x'] += E * w * t / L
        k['theta1'] += G * roark_J(w / 2, t / 2) / L
        rocking = 4 + 12 * a / L + 12 * (a / L) ** 2
        k['theta2'] += E * i_bend_z / L * rocking             # about y: the beams bend in z
        k['theta3'] += E * i_bend_y / L * rocking             # about z: the beams bend in y
    inert = {'theta1': inertia[0], 'theta2': inertia[1], 'theta3': inertia[2],
             'x': m, 'y': m, 'z': m}
    return k, inert


def natural_frequencies_hz(data):
    """{dof: sqrt(k / M) / 2 pi} for the decoupled DOFs above."""
    k, inert = stiffness_and_inertia(data)
    return {d: math.sqrt(k[d] / inert[d]) / (2 * math.pi) for d in DOFS}
