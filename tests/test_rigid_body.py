"""Rigid body in a moving frame (physics.md section 6): the three checks it names.

1. A torque-free body spinning about a non-principal axis conserves |H| (the angular
   momentum in inertial axes) and its kinetic energy, to 1e-8 relative over 1000 spin
   periods. The schema needs a suspension, so the body hangs on a bushing of zero
   stiffness. Integrated with `reference_solution` (DOP853, rtol 1e-10; measured |H|
   4.7e-10, energy 3.4e-9). LawsonRK4 would need more than 400 steps per period for 1e-8
   over 1000 periods (measured at 400: energy 3.7e-8, |H| 2.6e-8, 7 s), so it is checked
   here for its order instead. The invariants are computed from the Cardan angles with
   scipy's rotations, not with the model's kinematics.
2. A uniform frame acceleration a_F shifts the equilibrium by -m a_F / k per axis, k the
   closed-form stiffness of midos_gyro's beams (closed_forms.py), without its squeeze film
   so that k is the beams' alone.
3. The rotating-frame modes through `memsgyro modes --frame-rate`: a mass on an isotropic
   planar spring (omega0) in a frame spinning at W about the normal has the two in-plane
   modes omega0 + W and |omega0 - W| (physics.md section 6); and midos_gyro's y and z
   modes with a rate about x, against the roots of the same translational equation for
   two unequal springs.
"""

import json
import math

import numpy as np
import pytest
import yaml
from scipy.spatial.transform import Rotation

from closed_forms import stiffness_and_inertia
from memsgyro_sim.analysis.equilibrium import static_equilibrium
from memsgyro_sim.cli import main
from memsgyro_sim.model.assembly import DeviceModel
from memsgyro_sim.model.device import device_from_dict, resolve_device_path
from memsgyro_sim.model.dynamics import Dynamics
from memsgyro_sim.sim.inputs import Inputs
from memsgyro_sim.sim.integrator import LawsonRK4, reference_solution

ZERO6 = [[0.0] * 6] * 6


def direct_body_device(name, inertia, stiffness, mass=1e-7):
    """A device dict: a direct body with its CG at the origin on one bushing there."""
    return {'name': name,
            'body': {'mass': mass, 'cg': [0.0, 0.0, 0.0], 'inertia': inertia,
                     'extent': {'x': [-5e-4, 5e-4], 'y': [-5e-4, 5e-4], 'z': [-1e-5, 1e-5]}},
            'bushings': [{'name': 'spring', 'point': [0.0, 0.0, 0.0], 'stiffness': stiffness}]}


def film_free_gyro():
    data = yaml.safe_load(resolve_device_path('midos_gyro').read_text())
    del data['squeeze_films']
    return data


# --- 1. torque-free body ----------------------------------------------------------------------

def body_rate(theta, theta_dot):
    """Body-axes angular velocity for A = Rx(t1) Ry(t2) Rz(t3): from [w]x = A^T dA/dt,
    w = Rz^T Ry^T e1 t1' + Rz^T e2 t2' + e3 t3'."""
    e = np.eye(3)
    rz_t = Rotation.from_euler('z', theta[2]).inv()
    ry_t = Rotation.from_euler('y', theta[1]).inv()
    return (rz_t.apply(ry_t.apply(e[0])) * theta_dot[0] + rz_t.apply(e[1]) * theta_dot[1]
            + e[2] * theta_dot[2])


def invariants(states, inertia):
    """(H in inertial axes (n, 3), kinetic energy (n,)) of a body in a non-rotating frame."""
    H, T = [], []
    for y in states:
        w = body_rate(y[0:3], y[6:9])
        H.append(Rotation.from_euler('XYZ', y[0:3]).apply(inertia @ w))   # intrinsic x-y-z
        T.append(0.5 * w @ inertia @ w)
    return np.array(H), np.array(T)


W0 = 2 * np.pi * 1000.0                          # spin rate [rad/s]: one period per ms
# Solver scales of this motion: angles ~1 rad, rates ~W0 (translation stays zero).
SPIN_SCALES = np.r_[np.ones(3), np.full(3, 1e-6), np.full(3, W0), np.full(3, 1e-6 * W0)]


@pytest.fixture(scope='module')
def spinning_body():
    """(Dynamics, inertia, initial state) of a free body spinning about a non-principal axis.

    Principal moments 1 : 2 : 2.6 with principal axes turned 0.19 rad from the device axes;
    spin W0 along device x, 0.19 rad off the axis of least inertia: the body nutates (theta2
    swings by 0.76 rad) but stays clear of the Cardan singularity theta2 = pi/2.
    """
    turn = Rotation.from_rotvec([0.1, 0.15, 0.05]).as_matrix()
    inertia = turn @ np.diag([1.0, 2.0, 2.6]) @ turn.T * 1e-14
    dyn = Dynamics(DeviceModel.from_device(device_from_dict(
        direct_body_device('free', inertia.tolist(), ZERO6))))
    y0 = np.zeros(12)
    y0[6] = W0                                     # theta = 0, so B = 1: omega = (W0, 0, 0)
    return dyn, inertia, y0


@pytest.mark.slow
def test_torque_free_body_conserves_H_and_energy(spinning_body):
    dyn, inertia, y0 = spinning_body
    periods = 1000
    t = np.linspace(0.0, periods * 2 * np.pi / W0, 1001)
    rtol = 1e-10
    traj = reference_solution(dyn, Inputs(dyn.model.source_names), t, y0=y0, rtol=rtol,
                              atol=rtol * SPIN_SCALES)
    H, T = invariants(traj.y, inertia)
    h = np.linalg.norm(H, axis=1)
    dh, dT = np.abs(h / h[0] - 1).max(), np.abs(T / T[0] - 1).max()
    print(f'over {periods} periods: |H| {dh:.2e}, kinetic energy {dT:.2e}, H direction '
          f'{np.abs(H - H[0]).max() / h[0]:.2e}; theta2 up to {np.abs(traj.y[:, 1]).max():.2f}')
    assert np.abs(traj.y[:, 1]).max() > 0.5, 'the spin should nutate (non-principal axis)'
    assert dh < 1e-8 and dT < 1e-8


def test_lawson_rk4_is_fourth_order_on_the_nutating_body(spinning_body):
    """Here the whole motion is in the stepper's nonlinear remainder (no spring: L only
    integrates positions), unlike midos_gyro's near-linear response (test_integrator.py).
    Ten periods at 100 and 200 steps per period against DOP853 at rtol 1e-12: the angle
    error must fall by 2^p, p within 4 +- 0.5 (measured 15.5, p = 3.95)."""
    dyn, _, y0 = spinning_body
    period = 2 * np.pi / W0
    t_end = 10 * period
    inputs = Inputs(dyn.model.source_names)
    ref = reference_solution(dyn, inputs, np.array([0.0, t_end]), y0=y0, rtol=1e-12,
                             atol=1e-12 * SPIN_SCALES).y[-1]
    err = [np.abs(LawsonRK4(dyn, period / n).run(inputs, t_end, y0=y0).y[-1, :3]
                  - ref[:3]).max() for n in (100, 200)]
    order = math.log2(err[0] / err[1])
    print(f'angle error after 10 periods: {err[0]:.2e} rad (100 steps), {err[1]:.2e} rad '
          f'(200 steps): order {order:.2f}')
    assert 3.5 < order < 4.5


# --- 2. uniform frame acceleration ------------------------------------------------------------

def test_frame_acceleration_shifts_equilibrium_by_m_a_over_k():
    data = film_free_gyro()
    k, inert = stiffness_and_inertia(data)
    dyn = Dynamics(DeviceModel.from_device(device_from_dict(data, 'midos_gyro')))
    a = np.array([300.0, -200.0, 100.0])           # m/s^2, all three axes at once
    x, _ = static_equilibrium(dyn, a_frame=a)
    expected = -inert['x'] * a / np.array([k['x'], k['y'], k['z']])
    print('shift / (-m a / k) - 1:', x[3:] / expected - 1)
    # Force at the CG, beams at the CG's height: no rotation. The equilibrium solver stops
    # at 1e-15 of the state scale, i.e. ~1e-10 relative for the stiff axial x.
    np.testing.assert_allclose(x[3:], expected, rtol=1e-8)
    assert np.abs(x[:3]).max() < 1e-12


# --- 3. rotating-frame modes through the CLI --------------------------------------------------

def cli_modes(capsys, path, rate):
    code = main(['modes', '--device', str(path), '--frame-rate', *map(str, rate), '--json'])
    out = capsys.readouterr()
    assert code == 0, out.err
    return json.loads(out.out)['modes']


def test_isotropic_spring_splits_into_w0_plus_minus_W(capsys, tmp_path):
    m = 1e-7
    w0, wz = 2 * np.pi * 2000.0, 2 * np.pi * 3000.0
    k_rot = 1e-14 * (2 * np.pi * 20e3) ** 2        # rotations at ~20 kHz, out of the way
    stiffness = np.diag([m * w0 ** 2, m * w0 ** 2, m * wz ** 2, k_rot, k_rot, k_rot])
    path = tmp_path / 'isotropic.yaml'
    path.write_text(yaml.safe_dump(direct_body_device(
        'isotropic', np.diag([1e-14, 1e-14, 2e-14]).tolist(), stiffness.tolist(), m)))
    W = 0.25 * w0
    found = cli_modes(capsys, path, (0.0, 0.0, W))
    planar = sorted(f['frequency_hz'] for f in found if f['dominant_dof'] in ('x', 'y'))
    z = [f['frequency_hz'] for f in found if f['dominant_dof'] == 'z']
    expected = [(w0 - W) / (2 * np.pi), (w0 + W) / (2 * np.pi)]
    # Dropping the centripetal term would give sqrt(w0^2 + W^2) -+ W: 4 % off here.
    wrong = [(math.hypot(w0, W) - W) / (2 * np.pi), (math.hypot(w0, W) + W) / (2 * np.pi)]
    print(f'in-plane modes {planar} Hz, closed form {expected}, without centripetal {wrong}')
    # 1e-6: the modes come from a finite-difference Jacobian (measured agreement 1e-15).
    assert planar == pytest.approx(expected, rel=1e-6)
    assert z == pytest.approx([wz / (2 * np.pi)], rel=1e-6)      # W along z: z unaffected
    assert abs(wrong[0] / expected[0] - 1) > 0.03


def coupled_yz_hz(wy2, wz2, W):
    """y and z modes with a frame rate W about x (physics.md section 6, translation):
    y'' - 2 W z' + (wy^2 - W^2) y = 0, z'' + 2 W y' + (wz^2 - W^2) z = 0. With e^(i lam t):
    (wy^2 - W^2 - lam^2)(wz^2 - W^2 - lam^2) = 4 W^2 lam^2, a quadratic in lam^2."""
    s = wy2 + wz2 + 2 * W ** 2
    p = (wy2 - W ** 2) * (wz2 - W ** 2)
    root = math.sqrt(s * s - 4 * p)
    return [math.sqrt((s - root) / 2) / (2 * np.pi), math.sqrt((s + root) / 2) / (2 * np.pi)]


@pytest.mark.parametrize('W', [500.0, 2500.0])
def test_gyro_y_z_modes_in_a_frame_rotating_about_x(capsys, tmp_path, W):
    data = film_free_gyro()
    k, inert = stiffness_and_inertia(data)
    path = tmp_path / 'midos_no_film.yaml'
    path.write_text(yaml.safe_dump(data))
    found = cli_modes(capsys, path, (W, 0.0, 0.0))
    got = sorted(f['frequency_hz'] for f in found if f['dominant_dof'] in ('y', 'z'))
    expected = coupled_yz_hz(k['y'] / inert['y'], k['z'] / inert['z'], W)
    still = [math.sqrt(k[d] / inert[d]) / (2 * np.pi) for d in ('z', 'y')]
    print(f'W = {W} rad/s: z, y modes {got} Hz, closed form {expected}, at rest {still}')
    assert got == pytest.approx(expected, rel=1e-6)
    # The rate moves the modes measurably (0.28 % at 500 rad/s), so the check has teeth.
    assert abs(got[0] / still[0] - 1) > 1e-3
