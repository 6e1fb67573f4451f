"""The `gyro:` section of a device file: drive loop, pick-offs, demodulation and noise switches.

These are the electronics around the proof mass (physics.md section 5). Every field has a
default, so a device file without a `gyro:` section is still a complete (if untuned) gyro:
drive on source `drive` along z, sense along y, rate input about x.
"""

from __future__ import annotations

from typing import Literal, Optional

from pydantic import Field, StrictBool, StrictInt, model_validator

from memsgyro_sim.model.schema_types import KeyPathError, Real, StrictModel, unit

DOF_NAMES = ('theta1', 'theta2', 'theta3', 'x', 'y', 'z')
Dof = Literal['theta1', 'theta2', 'theta3', 'x', 'y', 'z']
Axis = Literal['x', 'y', 'z']


class Pickoff(StrictModel):
    """A displacement pick-off: the readout of one coordinate, with its white noise floor.

    `optical` is the seed paper's MIDOS readout (a light source above the mass, photodiodes
    under it); `capacitive` a charge amplifier on the sense electrodes. The simulator treats
    both as gain times displacement plus white displacement noise; the kind is recorded so a
    run says what readout its noise floor stands for.
    """

    kind: Literal['optical', 'capacitive'] = Field('optical', description='readout principle')
    gain: Real = Field(1.0e6, gt=0, le=1e15, json_schema_extra=unit('V/m'),
                       description='output voltage per displacement')
    displacement_noise: Real = Field(
        1.0e-13, ge=0, le=1e-6, json_schema_extra=unit('m/sqrt(Hz)'),
        description='white displacement noise, one-sided amplitude spectral density')


class DriveConfig(StrictModel):
    """How the drive mode is excited and, in closed loop, regulated (PLL + AGC)."""

    mode: Literal['closed_loop', 'open_loop', 'direct'] = Field(
        'closed_loop', description='closed_loop: PLL locks the frequency to the drive '
        'resonance and AGC holds the amplitude; open_loop: fixed frequency and AC amplitude; '
        'direct: the drive voltage is applied as commanded. The rate output is calibrated at '
        'the file\'s operating point: closed_loop at the set-point amplitude at the lock; '
        'open_loop by noise-free runs at its frequency, AC amplitude and bias (gyro_node '
        'and memsgyro simulate: under their gravity, as midos_gyro\'s open-loop scale factor '
        'moves by up to 9 % with it; a drive voltage or bias set at launch or later moves '
        'the output with it; runs longer than 300 s, a drive Q above ~1.5e5, are refused); '
        'direct as '
        'closed_loop, so it reads the rate only for a drive at the set-point amplitude at '
        'resonance. The noise budget (memsgyro mdr) is closed_loop\'s')
    source: str = Field('drive', description='voltage source of the drive electrodes')
    dof: Dof = Field('z', description='coordinate of the drive motion')
    dc_bias: Real = Field(5.0, ge=-1000, le=1000, json_schema_extra=unit('V'),
                          description='DC bias V_dc on the drive electrodes')
    amplitude_setpoint: Real = Field(1.0e-6, gt=0, le=1e-3, json_schema_extra=unit('m'),
                                     description='drive amplitude the AGC holds')
    supply_limit: Real = Field(5.0, gt=0, le=1000, json_schema_extra=unit('V'),
                               description='largest AC amplitude the AGC may apply')
    frequency: Optional[Real] = Field(
        None, gt=0, le=1e7, json_schema_extra=unit('Hz'),
        description='open loop: drive frequency; closed loop: the PLL start frequency '
        '(default: the drive resonance of the linearised model)')
    ac_amplitude: Real = Field(0.05, ge=0, le=1000, json_schema_extra=unit('V'),
                               description='open loop: AC amplitude V_ac')
    pll_bandwidth: Real = Field(20.0, gt=0, le=1e4, json_schema_extra=unit('Hz'),
                                description='PLL loop crossover frequency')
    agc_bandwidth: Real = Field(10.0, gt=0, le=1e4, json_schema_extra=unit('Hz'),
                                description='AGC loop crossover frequency')
    detector_bandwidth: Real = Field(
        200.0, gt=0, le=1e5, json_schema_extra=unit('Hz'),
        description='corner of the 4th-order Butterworth low-pass in the drive demodulator')
    lock_phase_tolerance: Real = Field(0.02, gt=0, le=1.5, json_schema_extra=unit('rad'),
                                       description='|phase error| below which the PLL counts '
                                       'as locked')
    lock_amplitude_tolerance: Real = Field(
        0.01, gt=0, le=1, json_schema_extra=unit('1'),
        description='relative amplitude error below which the AGC counts as settled')
    lock_hold_time: Real = Field(0.02, ge=0, le=10, json_schema_extra=unit('s'),
                                 description='both within tolerance for this long = locked')
    pickoff: Pickoff = Field(Pickoff(), description='readout of the drive motion')


class SenseConfig(StrictModel):
    """Sense pick-off, synchronous demodulation and the output stream."""

    dof: Dof = Field('y', description='coordinate of the Coriolis (sense) motion')
    bias_source: Optional[str] = Field(None, description='voltage source of the sense-tuning '
                                       'electrodes (none: no tuning bias)')
    dc_bias: Real = Field(0.0, ge=-1000, le=1000, json_schema_extra=unit('V'),
                          description='DC bias on bias_source (electrostatic spring softening)')
    pickoff: Pickoff = Field(Pickoff(), description='readout of the sense motion')
    bandwidth: Real = Field(100.0, gt=0, le=1e4, json_schema_extra=unit('Hz'),
                            description='corner of the output low-pass (Butterworth)')
    filter_order: StrictInt = Field(4, ge=1, le=8, json_schema_extra=unit('1'),
                                    description='order of the output low-pass')
    output_rate: Real = Field(1000.0, gt=0, le=1e5, json_schema_extra=unit('Hz'),
                              description='rate of output samples')

    @model_validator(mode='after')
    def _below_nyquist(self):
        if self.bandwidth >= self.output_rate / 2:
            raise KeyPathError([(('bandwidth',), f'{self.bandwidth:g} Hz is not below the '
                                 f'output Nyquist frequency; allowed: (0, output_rate / 2 = '
                                 f'{self.output_rate / 2:g}) Hz')])
        return self


class NoiseConfig(StrictModel):
    """Noise sources; each can be switched off. One seed (given at run time) fixes them all."""

    thermomechanical: StrictBool = Field(True, description='Brownian force noise from every '
                                         'damper (fluctuation-dissipation, 4 k_B T c)')
    readout: StrictBool = Field(True, description='pick-off displacement noise')
    drive_voltage: StrictBool = Field(False, description='white noise on the drive voltage')
    drive_voltage_density: Real = Field(
        1.0e-6, ge=0, le=1.0, json_schema_extra=unit('V/sqrt(Hz)'),
        description='drive-voltage noise, one-sided amplitude spectral density')


class GyroConfig(StrictModel):
    """The vibratory-gyroscope electronics around the proof mass."""

    rate_axis: Axis = Field('x', description='frame axis of the sensitive rate input')
    drive: DriveConfig = Field(DriveConfig(), description='drive excitation and loop')
    sense: SenseConfig = Field(SenseConfig(), description='sense readout and demodulation')
    noise: NoiseConfig = Field(NoiseConfig(), description='noise sources')
    steps_per_drive_period: StrictInt = Field(
        8, ge=4, le=1000, json_schema_extra=unit("1"),
        description='integrator steps per drive period (at least; rounded up so that an '
        'output period holds a whole number of steps)')
    frame_time_constant: Real = Field(
        1.0e-3, gt=0, le=10, json_schema_extra=unit('s'),
        description='time constant of the critically damped filter from the commanded frame '
        'rate to the applied one (its derivative is the angular acceleration)')
    full_scale: Real = Field(10.0, gt=0, le=1e4, json_schema_extra=unit('rad/s'),
                             description='documented linear input range of the rate')

    @model_validator(mode='after')
    def _distinct_axes(self):
        if self.drive.dof == self.sense.dof:
            raise ValueError(f'drive.dof and sense.dof must differ, both are {self.sense.dof!r}')
        return self
