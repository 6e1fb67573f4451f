"""Kalibr ``imu.yaml`` export of Allan-deviation noise terms.

Kalibr's IMU noise model (ethz-asl/kalibr wiki, "IMU Noise Model",
https://github.com/ethz-asl/kalibr/wiki/IMU-Noise-Model) writes the gyro
white noise as a continuous-time process n(t) of strength sigma_g with
E[n(t1) n(t2)] = sigma_g**2 delta(t1 - t2), simulated in discrete time as
sigma_gd = sigma_g / sqrt(dt).  sigma_g**2 is therefore the *two-sided* PSD
level, and the Allan variance of such a sequence is sigma_gd**2 dt / tau =
sigma_g**2 / tau, so

    gyroscope_noise_density [rad/s/sqrt(Hz)] = sigma_g = N   (IEEE 952 ARW, sigma at tau = 1 s)

(not the one-sided density n = sqrt(2) N).  Likewise the bias random walk
b' = sigma_bg w(t) (discrete sigma_bgd = sigma_bg sqrt(dt)) has Allan variance
sigma_bg**2 tau / 3, so

    gyroscope_random_walk [rad/s^2/sqrt(Hz)] = sigma_bg = K  (IEEE 952 RRW, sigma at tau = 3 s).

Bias instability B is not a Kalibr parameter (Kalibr issue #345); it is written
as a comment only.  Values are written as measured: no "inflation" factor.
"""

from __future__ import annotations

import math
from typing import Mapping, Optional

from memsgyro_sim.analysis.allan import NoiseTerms

__all__ = ['kalibr_imu_yaml', 'ACCEL_PLACEHOLDER', 'KALIBR_WIKI_URL']

KALIBR_WIKI_URL = 'https://github.com/ethz-asl/kalibr/wiki/IMU-Noise-Model'

#: Placeholders for the accelerometer keys of a gyro-only device: the ADIS16448
#: example ``imu.yaml`` printed by ``kalibr_calibrate_imu_camera --help``
#: [m/s^2/sqrt(Hz)] and [m/s^3/sqrt(Hz)].  NOT measured by memsgyro_sim.
ACCEL_PLACEHOLDER = {
    'accelerometer_noise_density': 0.006,
    'accelerometer_random_walk': 0.0002,
}


def _positive(name: str, value: float) -> float:
    """Kalibr's ConfigReader.ImuParameters rejects values <= 0: check here, early."""
    v = float(value)
    if not (math.isfinite(v) and v > 0.0):
        raise ValueError('%s must be finite and > 0 (Kalibr requirement), got %r' % (name, value))
    return v


def _yaml_float(v: float) -> str:
    """Float literal that YAML 1.1 (PyYAML, which Kalibr uses) reads as a float.

    PyYAML's resolver needs a '.' in the mantissa: '3e-05' would load as the
    *string* '3e-05', '3.0e-05' as the float.  9 significant digits.
    """
    text = '%.9g' % v
    mant, sep, exp = text.partition('e')
    if '.' not in mant:
        mant += '.0'
    return mant + sep + exp


def _yaml_str(s: str) -> str:
    """Double-quoted YAML scalar (escapes backslash and quote)."""
    return '"%s"' % s.replace('\\', '\\\\').replace('"', '\\"')


def kalibr_imu_yaml(noise_terms: NoiseTerms, update_rate_hz: float, rostopic: str,
                    accel: Optional[Mapping[str, float]] = None) -> str:
    """Kalibr ``imu.yaml`` text for a gyro characterised by :func:`fit_noise_terms`.

    * ``gyroscope_noise_density`` = N = ``noise_terms.arw_rad_s_rthz``
      [rad/s/sqrt(Hz)], two-sided (Kalibr sigma_g, module docstring).
    * ``gyroscope_random_walk`` = K = ``noise_terms.rate_random_walk_rad_s2_rthz``
      [rad/s^2/sqrt(Hz)].  If K was not identifiable, its upper bound
      ``rate_random_walk_upper_bound_rad_s2_rthz`` is written instead, with a
      comment saying so (Kalibr needs a value > 0; an upper bound errs towards
      trusting the gyro bias less).
    * ``accelerometer_noise_density`` [m/s^2/sqrt(Hz)] and
      ``accelerometer_random_walk`` [m/s^3/sqrt(Hz)] from ``accel`` (a mapping
      with exactly these Kalibr key names), else :data:`ACCEL_PLACEHOLDER`
      with a comment that they are not measured.
    * ``update_rate`` [Hz] must be the rate of the recorded IMU messages.

    Raises ValueError if N is None (nothing sensible to write) or any value <= 0.
    """
    if noise_terms.arw_rad_s_rthz is None:
        raise ValueError('ARW not identified (%s): cannot write gyroscope_noise_density'
                         % noise_terms.arw_reason)
    gnd = _positive('gyroscope_noise_density', noise_terms.arw_rad_s_rthz)
    lines = [
        '# Kalibr IMU noise parameters written by memsgyro_sim.analysis.kalibr',
        '# Noise model: %s' % KALIBR_WIKI_URL,
        '# gyroscope_noise_density = ARW N = Allan deviation at tau = 1 s on the -1/2 line',
        '#   (continuous-time, two-sided; one-sided density would be sqrt(2) N).',
        '# gyroscope_random_walk = RRW K = Allan deviation at tau = 3 s on the +1/2 line.',
        '# Values as measured, no inflation factor applied.',
    ]
    if noise_terms.bias_instability_rad_s is not None:
        lines.append('# (info, not used by Kalibr) bias instability B = %.6g rad/s = %.6g deg/h '
                     'at tau = %.6g s' % (noise_terms.bias_instability_rad_s,
                                          noise_terms.bias_instability_deg_h,
                                          noise_terms.bias_instability_tau_s))
    if noise_terms.rate_random_walk_rad_s2_rthz is not None:
        grw = _positive('gyroscope_random_walk', noise_terms.rate_random_walk_rad_s2_rthz)
        grw_comment = '# rad/s^2/sqrt(Hz), measured'
    else:
        bound = noise_terms.rate_random_walk_upper_bound_rad_s2_rthz
        if bound is None:
            raise ValueError('RRW neither identified nor bounded: cannot write '
                             'gyroscope_random_walk')
        grw = _positive('gyroscope_random_walk', bound)
        lines.append('# gyroscope_random_walk: NOT identified in the record (%s);'
                     % noise_terms.rate_random_walk_reason)
        lines.append('#   the value written is the 1-sigma UPPER BOUND the data support.')
        grw_comment = '# rad/s^2/sqrt(Hz), upper bound, not measured'
    if accel is not None:
        and_ = _positive('accelerometer_noise_density', accel['accelerometer_noise_density'])
        arw_ = _positive('accelerometer_random_walk', accel['accelerometer_random_walk'])
        acc_note = 'measured (supplied by caller)'
    else:
        and_ = ACCEL_PLACEHOLDER['accelerometer_noise_density']
        arw_ = ACCEL_PLACEHOLDER['accelerometer_random_walk']
        lines.append('# accelerometer_*: NOT MEASURED. memsgyro_sim is a gyro-only device; '
                     'placeholders =')
        lines.append('#   the ADIS16448 example of kalibr_calibrate_imu_camera --help. '
                     'Replace before calibrating.')
        acc_note = 'PLACEHOLDER, not measured'
    rate = _positive('update_rate', update_rate_hz)
    if not rostopic:
        raise ValueError('rostopic must be a non-empty topic name')
    lines += [
        'accelerometer_noise_density: %s  # m/s^2/sqrt(Hz), %s' % (_yaml_float(and_), acc_note),
        'accelerometer_random_walk: %s  # m/s^3/sqrt(Hz), %s' % (_yaml_float(arw_), acc_note),
        'gyroscope_noise_density: %s  # rad/s/sqrt(Hz), measured' % _yaml_float(gnd),
        'gyroscope_random_walk: %s  %s' % (_yaml_float(grw), grw_comment),
        'rostopic: %s' % _yaml_str(rostopic),
        'update_rate: %s  # Hz' % _yaml_float(rate),
    ]
    return '\n'.join(lines) + '\n'
