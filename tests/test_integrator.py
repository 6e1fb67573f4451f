"""The Lawson-RK4 integrator against the DOP853 reference, input edges, pull-in, blow-up.

Accuracy: midos_gyro driven by `sine:5:0.01:1988` on `drive` (a 5 V step in the DC bias at
t = 0 that rings the z mode, plus a 10 mV drive at 1988 Hz) in a frame turning at 1 rad/s
about x (so y carries the Coriolis response), over 2 ms. The error of a signal is
max |y_lawson - y_ref| / max |y_ref| over the Lawson step ends. The reference is
`reference_solution` (DOP853, rtol 1e-10, atol = rtol x state scales); its own error,
against rtol 1e-12, is 3.3e-8 in y (y stays 200x below the 3 nm state scale, so atol rules
it) and 7e-10 in z: more than 10x below every error it is used to measure (checked below).

Measured at 24 steps per drive period: y 1.3e-5, z 1.8e-6; at 48: y 7.0e-7, z 1.15e-7.
Tolerances at 24 steps: y 3e-5, z 5e-6, about 2.5x the measurement, so that a slower
order (an input tabulated at the wrong half step, a wrong stage weight) fails, while both
stay far below the 1e-4 that would show in a scale factor. Fourth order: halving the step
divides the error by 2^p with p within 4 +- 0.5 (measured 15.9 in z, 18.3 in y; a third-
or fifth-order method would give 8 or 32).
"""

import math

import numpy as np
import pytest

from memsgyro_sim.model.assembly import DeviceModel
from memsgyro_sim.model.device import load_device
from memsgyro_sim.model.dynamics import Dynamics
from memsgyro_sim.sim.inputs import Inputs
from memsgyro_sim.sim.integrator import LawsonRK4, PullIn, reference_solution
from memsgyro_sim.sim.waveforms import Constant, Square, Step, parse_waveform

F_DRIVE = 1988.0                      # Hz
DURATION = 2e-3                       # s
TOL_24 = {'y': 3e-5, 'z': 5e-6}
ORDER_BAND = (3.5, 4.5)
SIGNALS = {'y': 4, 'z': 5}            # state index
RATE_X = (Constant(1.0), Constant(0.0), Constant(0.0))   # rad/s


@pytest.fixture(scope='module')
def gyro():
    return Dynamics(DeviceModel.from_device(load_device('midos_gyro')))


@pytest.fixture(scope='module')
def drive_inputs(gyro):
    return Inputs(gyro.model.source_names, {'drive': parse_waveform('sine:5:0.01:1988')},
                  frame_rate=RATE_X)


def errors(traj, ref, signals=tuple(SIGNALS)):
    """{signal: max |error| / max |reference|} at the trajectory's times."""
    assert np.array_equal(traj.t, ref.t)
    return {s: float(np.abs(traj.y[:, SIGNALS[s]] - ref.y[:, SIGNALS[s]]).max()
                     / np.abs(ref.y[:, SIGNALS[s]]).max()) for s in signals}


@pytest.fixture(scope='module')
def runs(gyro, drive_inputs):
    """{steps per drive period: (Lawson trajectory, reference at its times)}."""
    out = {}
    for n in (24, 48):
        traj = LawsonRK4(gyro, 1.0 / (n * F_DRIVE)).run(drive_inputs, DURATION)
        out[n] = traj, reference_solution(gyro, drive_inputs, traj.t)
    return out


def test_reference_is_converged(gyro, drive_inputs, runs):
    """rtol 1e-10 against 1e-12: at most a tenth of the smallest Lawson error it measures
    (48 steps per period: y 7.0e-7, z 1.15e-7)."""
    _, ref = runs[48]
    tight = reference_solution(gyro, drive_inputs, ref.t, rtol=1e-12)
    e = errors(ref, tight)
    print('reference (rtol 1e-10) vs rtol 1e-12:', e)
    assert e['y'] < 7e-8 and e['z'] < 1.1e-8


def test_accuracy_at_24_steps_per_period(runs):
    e = errors(*runs[24])
    print('24 steps per drive period:', e, '48:', errors(*runs[48]))
    for s, tol in TOL_24.items():
        assert e[s] < tol, s


def test_fourth_order_convergence(runs):
    coarse, fine = errors(*runs[24]), errors(*runs[48])
    for s in SIGNALS:
        order = math.log2(coarse[s] / fine[s])
        print(f'{s}: error ratio {coarse[s] / fine[s]:.2f}, order {order:.2f}')
        assert ORDER_BAND[0] < order < ORDER_BAND[1], s


# --- input discontinuities --------------------------------------------------------------------

class HiddenStep(Step):
    """A step that does not announce its time: the stepper cannot land on it."""

    def breakpoints(self, t0, t1):
        return []


def test_step_lands_on_a_step_edge(gyro):
    dt = 1.0 / (24 * F_DRIVE)
    t_step = 0.3e-3 + 0.37 * dt                   # off the regular grid
    true = Inputs(gyro.model.source_names, {'drive': Step(0.0, 5.0, t_step)})
    traj = LawsonRK4(gyro, dt).run(true, DURATION)
    assert np.abs(traj.t - t_step).min() < 1e-9 * dt
    assert np.diff(traj.t).max() < dt * (1 + 1e-9)
    landed = errors(traj, reference_solution(gyro, true, traj.t), ('z',))['z']
    # The same input with its edge hidden from the stepper (not from the reference).
    hidden = Inputs(gyro.model.source_names, {'drive': HiddenStep(0.0, 5.0, t_step)})
    blind = LawsonRK4(gyro, dt).run(hidden, DURATION)
    missed = errors(blind, reference_solution(gyro, true, blind.t), ('z',))['z']
    print(f'z error: edge landed {landed:.2e}, edge missed {missed:.2e}')
    assert landed < TOL_24['z']
    assert missed > 1e-3                         # what landing buys: O(1) -> 4th order


def test_square_wave_edges_all_land(gyro):
    dt = 1.0 / (24 * F_DRIVE)
    inputs = Inputs(gyro.model.source_names, {'drive': Square(0.0, 5.0, 3000.0, 0.3, 0.11e-3)})
    edges = inputs.breakpoints(0.0, DURATION)
    assert len(edges) == 12
    traj = LawsonRK4(gyro, dt).run(inputs, DURATION)
    assert max(np.abs(traj.t - e).min() for e in edges) < 1e-9 * dt
    # Without a frame rate y stays zero: only z has an error to measure.
    e = errors(traj, reference_solution(gyro, inputs, traj.t), ['z'])['z']
    print(f'square wave, z error {e:.2e}')
    assert e < TOL_24['z']


# --- pull-in and blow-up ----------------------------------------------------------------------

@pytest.fixture(scope='module')
def actuator():
    dyn = Dynamics(DeviceModel.from_device(load_device('torsion_actuator')))
    fn, _ = dyn.model.undamped_modes()
    return dyn, 1.0 / (60 * fn.min())               # the CLI's default step


def test_pullin_raised_beyond_pullin_voltage(actuator):
    """A 60 V step on `outer` (static pull-in 48 V) snaps the plate: PullIn with the time
    and gap; the reference is out of contact one step earlier and in contact then."""
    dyn, dt = actuator
    t_step = 1e-4
    inputs = Inputs(dyn.model.source_names, {'v_outer': Step(0.0, 60.0, t_step)})
    with pytest.raises(PullIn) as info:
        LawsonRK4(dyn, dt).run(inputs, 1e-3)
    e = info.value
    contact = dyn.model.device.contact_gap_fraction
    print(f'{e}; {(e.t - t_step) * 1e6:.2f} us after the step')
    assert t_step < e.t < 1e-3
    assert e.gap_fraction < contact and dyn.min_gap_fraction(e.y) == e.gap_fraction
    assert f'{e.t:.6g}' in str(e) and f'{e.gap_fraction:.3g}' in str(e)
    ref = reference_solution(dyn, inputs, np.array([0.0, e.t - dt, e.t]))
    assert dyn.min_gap_fraction(ref.y[1]) > contact > dyn.min_gap_fraction(ref.y[2])


def test_a_contact_in_a_block_of_its_own_ends_the_samples_at_the_last_free_state():
    """midos_gyro's plate 0.5 um from contact, moving at 0.202 m/s toward the drive
    electrode, with a voltage step at 2.5 dt: the run is cut into blocks of 2 steps and
    0.5 dt, and the contact falls in the first step of the second block. With no sample
    kept in between (sample_every huge, as dynamic_pullin runs), the samples are the start
    and the last state free of contact at 2 dt (this raised IndexError on the empty
    block)."""
    dyn = Dynamics(DeviceModel.from_device(load_device('midos_gyro')))
    dt = 1e-6
    y0 = np.zeros(12)
    y0[5], y0[11] = -9.0e-6, -0.202
    inputs = Inputs(dyn.model.source_names, {'drive': Step(0.0, 1.0, 2.5 * dt)})
    with pytest.raises(PullIn) as info:
        LawsonRK4(dyn, dt).run(inputs, 10 * dt, y0, sample_every=10 ** 9)
    e = info.value
    assert e.t == pytest.approx(2.5 * dt, rel=1e-9)
    assert e.trajectory.t == pytest.approx([0.0, 2 * dt], rel=1e-9, abs=0)
    contact = dyn.model.device.contact_gap_fraction
    assert dyn.min_gap_fraction(e.trajectory.y[-1]) > contact > e.gap_fraction


def test_no_pullin_below_the_dynamic_threshold(actuator):
    """40 V (83 % of the static 48 V) applied as a step: the plate overshoots and settles;
    the gap never closes by half (measured: by 25 %), and no PullIn is raised."""
    dyn, dt = actuator
    inputs = Inputs(dyn.model.source_names, {'v_outer': Step(0.0, 40.0, 1e-4)})
    traj = LawsonRK4(dyn, dt).run(inputs, 1e-3)
    assert min(dyn.min_gap_fraction(y) for y in traj.y) > 0.5


@pytest.mark.parametrize('inputs', [
    dict(voltages={'drive': Constant(math.nan)}),
    dict(frame_rate=(Constant(1e160), Constant(0.0), Constant(0.0))),   # W^2 overflows
], ids=['nan_voltage', 'overflowing_rate'])
def test_non_finite_state_raises(gyro, inputs):
    run = LawsonRK4(gyro, 1.0 / (24 * F_DRIVE))
    with pytest.raises(FloatingPointError, match='non-finite'):
        run.run(Inputs(gyro.model.source_names, **inputs), 1e-4)
