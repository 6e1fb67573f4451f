"""The gyro's noise budget from the linearised model: scale factor, rate noise, ARW, MDR.

Conventions (docs/noise.md): densities are one-sided amplitude spectral densities. Each
source's displacement PSD S_s at the sense coordinate, at the drive frequency, becomes a
rate density through the single-phase synchronous demodulator I = 2 LPF(y r_I): the
baseband PSD of I is 2 S_s (noise from f_d + f and f_d - f adds; the quadrature half is
rejected, Leland 2005, IEEE Sensors J. 5(3):493), so n_rate = sqrt(2 S_s) / SF. The ARW is
N = n_rate / sqrt(2) (IEEE Std 952-1997 uses two-sided densities; Allan deviation at
tau = 1 s). The MDR in a bandwidth BW is sqrt(int_0^BW n_rate(f)^2 df) (physics.md section
5: n_rate sqrt(BW) for a flat density), with n_rate(f) the density at baseband frequency f:
the noise at f_d + f and f_d - f, S_s(f_d + f) + S_s(f_d - f), over the rate response at f
(`GyroResponse.rate_response`). Mode-split, n_rate(f) is flat over a BW well below the
split; near mode matching the rate response falls beyond the sense mode's half-bandwidth
f_s / 2 Q_s while the readout noise does not, and the MDR grows accordingly.

Sources:
- thermomechanical, per damper i: one-sided force PSD 4 k_B T C_i (the fluctuation-
  dissipation theorem with the damping matrix C_i the dynamics use), S_s = e_s H B_i
  (4 k_B T C_i) (e_s H B_i)^H, B_i the map from the element's load to dy/dt;
- readout: the sense pick-off's white displacement noise n_p, S_s = n_p^2;
- drive voltage: white noise n_v on the drive source, S_s = |e_s H b_v|^2 n_v^2.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional, Union

import numpy as np
from scipy.constants import Boltzmann

from memsgyro_sim.analysis.gyro_response import (
    check_drive_reachable, GyroResponse, gyro_config, gyro_response)
from memsgyro_sim.arguments import finite_number
from memsgyro_sim.model.assembly import DeviceModel
from memsgyro_sim.model.device import as_device, Device, DeviceError
from memsgyro_sim.model.dynamics import Dynamics

RAD_S_TO_DEG_H = 180.0 / np.pi * 3600.0
BAND_POINTS = 400             # baseband frequencies of the MDR's integral over the bandwidth
VARIANCE_POINTS = 2000        # the same for the output variance's integral up to f_max


def arw_deg_rth(density_one_sided: float) -> float:
    """ARW [deg/sqrt(h)] from a one-sided rate density [rad/s/sqrt(Hz)]: N = n / sqrt(2)."""
    return density_one_sided / np.sqrt(2.0) * 180.0 / np.pi * 60.0


@dataclass
class NoiseBudget:
    """Scale factor and rate-noise figures of a gyro (SI; densities one-sided)."""

    scale_factor: float                       # m of sense amplitude per rad/s
    scale_factor_v: float                     # V of pick-off output per rad/s
    rate_noise_density_rad_s_rthz: float
    bandwidth_hz: float
    contributions: dict[str, float] = field(default_factory=dict)  # source -> density
    band_mdr: dict[str, float] = field(default_factory=dict)       # source -> MDR in BW
    drive_frequency_hz: float = 0.0
    sense_frequency_hz: float = 0.0
    drive_amplitude_m: float = 0.0
    quadrature_rad_s: float = 0.0

    @property
    def arw_deg_rth(self) -> float:
        return arw_deg_rth(self.rate_noise_density_rad_s_rthz)

    @property
    def mdr_rad_s(self) -> float:
        """Minimum detectable rate in the bandwidth: the sources' band MDRs in quadrature."""
        return float(np.sqrt(sum(m * m for m in self.band_mdr.values())))

    def to_dict(self) -> dict:
        total = self.mdr_rad_s ** 2
        return {
            'scale_factor': self.scale_factor,
            'scale_factor_unit': 'm/(rad/s)',
            'scale_factor_v_per_rad_s': self.scale_factor_v,
            'rate_noise_density_rad_s_rthz': self.rate_noise_density_rad_s_rthz,
            'arw_deg_rth': self.arw_deg_rth,
            'mdr_rad_s': self.mdr_rad_s,
            'mdr_deg_h': self.mdr_rad_s * RAD_S_TO_DEG_H,
            'bandwidth_hz': self.bandwidth_hz,
            'drive_frequency_hz': self.drive_frequency_hz,
            'sense_frequency_hz': self.sense_frequency_hz,
            'drive_amplitude_m': self.drive_amplitude_m,
            'quadrature_rad_s': self.quadrature_rad_s,
            'contributions': [
                {'source': name, 'rate_noise_density_rad_s_rthz': n,
                 'arw_deg_rth': arw_deg_rth(n), 'mdr_rad_s': self.band_mdr[name],
                 'share': (self.band_mdr[name] ** 2 / total) if total > 0 else 0.0}
                for name, n in self.contributions.items()],
        }


def element_input_maps(dyn: Dynamics, y: np.ndarray, volts: np.ndarray) -> np.ndarray:
    """B (n_el, 12, 6): d(dy/dt)/d(load of element i), exact (dy/dt is linear in loads)."""
    n_el = len(dyn.model.el_rho)
    base = dyn(y, volts)
    out = np.zeros((n_el, 12, 6))
    for i in range(n_el):
        for k in range(6):
            noise = np.zeros((n_el, 6))
            noise[i, k] = 1.0
            out[i, :, k] = dyn(y, volts, noise=noise) - base
    return out


def sideband_psd(dyn: Dynamics, resp: GyroResponse, f_hz: np.ndarray,
                 thermomechanical: bool = True, readout: bool = True,
                 drive_voltage: bool = False) -> dict:
    """{source: S_s(f_d + f) + S_s(f_d - f)}, each source's sense-displacement PSD [m^2/Hz]
    at both sidebands of the baseband frequencies f_hz (module docstring)."""
    cfg = gyro_config(dyn.model.device)
    model: DeviceModel = dyn.model
    f = np.asarray(f_hz, float)
    w = 2 * np.pi * f
    h = resp.sense_rows(np.r_[resp.omega + w, resp.omega - w])      # upper, lower sideband
    kT = Boltzmann * model.device.environment.temperature
    psd = {}                                                         # source -> (2 n_f,)
    if thermomechanical:
        B = element_input_maps(dyn, resp.y_eq, resp.volts)
        for name, Bi, Ci in zip(model.element_names, B, model.el_C):
            if np.any(Ci):
                g = h @ Bi
                psd[f'thermomechanical/{name}'] = np.einsum(
                    'wi,ij,wj->w', g, 4 * kT * Ci, g.conj()).real
    if readout:
        psd['readout'] = np.full(2 * f.size, cfg.sense.pickoff.displacement_noise ** 2)
    if drive_voltage:
        psd['drive_voltage'] = (np.abs(h @ resp.b_drive) ** 2
                                * cfg.noise.drive_voltage_density ** 2)
    return {k: np.maximum(v, 0.0)[:f.size] + np.maximum(v, 0.0)[f.size:]
            for k, v in psd.items()}


def rate_noise_psd(dyn: Dynamics, resp: GyroResponse, f_hz: np.ndarray,
                   **sources) -> dict:
    """{source: n_rate(f)^2}, the one-sided input-referred rate-noise PSD [(rad/s)^2/Hz] of
    each source at the baseband frequencies f_hz: `sideband_psd` over the rate response at
    f, squared (module docstring), at the set-point amplitude."""
    amplitude = gyro_config(dyn.model.device).drive.amplitude_setpoint
    response = resp.rate_response(np.asarray(f_hz, float), amplitude)
    return {k: v / response ** 2 for k, v in sideband_psd(dyn, resp, f_hz, **sources).items()}


def budget_from_response(dyn: Dynamics, resp: GyroResponse, bandwidth_hz: float,
                         thermomechanical: bool = True, readout: bool = True,
                         drive_voltage: bool = False) -> NoiseBudget:
    """The budget at an already linearised operating point (`gyro_response`)."""
    cfg = gyro_config(dyn.model.device)
    amplitude = cfg.drive.amplitude_setpoint
    sf = resp.scale_factor(amplitude)
    # Baseband frequencies 0 .. BW, geometric from 1e-9 BW: near mode matching the rate
    # response turns at f_s / 2 Q_s (3e-3 Hz for midos_gyro), and the trapezoid rule on
    # this grid integrates the resulting f^2 growth of the density to ~1e-4.
    f = np.r_[0.0, np.geomspace(1e-9 * bandwidth_hz, bandwidth_hz, BAND_POINTS)]
    density, band_mdr = {}, {}
    for k, n2 in rate_noise_psd(dyn, resp, f, thermomechanical=thermomechanical,
                                readout=readout, drive_voltage=drive_voltage).items():
        density[k] = float(np.sqrt(n2[0]))
        band_mdr[k] = float(np.sqrt(np.trapezoid(n2, f)))
    total = float(np.sqrt(sum(d * d for d in density.values())))
    return NoiseBudget(sf, sf * cfg.sense.pickoff.gain, total, bandwidth_hz, density,
                       band_mdr, resp.drive_frequency, resp.sense_mode_frequency, amplitude,
                       resp.quadrature_rate)


def output_variance(dyn: Dynamics, resp: GyroResponse, bandwidth_hz: float, order: int,
                    f_max_hz: float, **sources) -> float:
    """Variance [(rad/s)^2] of the rate output I / SF: int_0^f_max S(f) / SF^2 |H(f)|^2 df,
    S the sidebands' noise (`sideband_psd`) over the scale factor (the input-referred
    `rate_noise_psd` is that noise over the rate response at f instead), H the order-n
    Butterworth low-pass of corner bandwidth_hz, |H|^2 = 1 / (1 + (f/B)^2n).
    For white sideband noise it is n(0)^2 ENBW; near mode matching the Brownian noise has a
    peak at the split, which the grid resolves: geometric from 1e-9 B, and refined about
    |f_s - f_d| over 1e-3 to 1e3 times the sense half-bandwidth."""
    split = abs(resp.sense_mode_frequency - resp.drive_frequency)
    half = resp.sense_mode_frequency / (2 * resp.sense_q)
    around = split + half * np.r_[-np.geomspace(1e3, 1e-3, VARIANCE_POINTS // 4), 0.0,
                                  np.geomspace(1e-3, 1e3, VARIANCE_POINTS // 4)]
    f = np.unique(np.r_[0.0, np.geomspace(1e-9 * bandwidth_hz, f_max_hz, VARIANCE_POINTS),
                        around[(around > 0) & (around < f_max_hz)]])
    sf = resp.scale_factor(gyro_config(dyn.model.device).drive.amplitude_setpoint)
    n2 = sum(sideband_psd(dyn, resp, f, **sources).values()) / sf ** 2
    return float(np.trapezoid(n2 / (1 + (f / bandwidth_hz) ** (2 * order)), f))


def check_bandwidth(cfg, bandwidth_hz) -> float:
    """The MDR's bandwidth [Hz]: `bandwidth_hz`, or the output filter's if None; a finite
    number in (0, output_rate / 2]."""
    if bandwidth_hz is None:
        return float(cfg.sense.bandwidth)
    bw = finite_number('bandwidth', bandwidth_hz, 'Hz')
    nyquist = cfg.sense.output_rate / 2
    if not 0 < bw <= nyquist:
        raise ValueError(f'bandwidth must be in (0, {nyquist:g}] Hz (half of '
                         f'gyro.sense.output_rate), got {bw:g}')
    return bw


def noise_budget(device: Union[str, Device], bandwidth_hz: Optional[float] = None,
                 sense_bias: Optional[float] = None) -> NoiseBudget:
    """The budget of a device file with its noise switches (`gyro.noise`).

    The MDR is over `bandwidth_hz`, by default the output filter's `gyro.sense.bandwidth`
    (``memsgyro mdr`` takes 10 Hz unless given --bandwidth); at most half the output rate.
    """
    dev = as_device(device)
    cfg = gyro_config(dev)
    if cfg.drive.mode != 'closed_loop':
        raise DeviceError(
            f'gyro.drive.mode: the noise budget is the closed-loop gyro\'s (the PLL at the '
            f'drive resonance, the AGC at gyro.drive.amplitude_setpoint); {cfg.drive.mode!r} '
            'drives at a set frequency and voltage, whose amplitude and phase it does not '
            'model; allowed: closed_loop (or measure the open-loop run: memsgyro simulate '
            '--out RUN.mcap, then memsgyro analyze)')
    bw = check_bandwidth(cfg, bandwidth_hz)
    if sense_bias is not None:
        sense_bias = finite_number('sense_bias', sense_bias, 'V')
    dyn = Dynamics(DeviceModel.from_device(dev))
    resp = gyro_response(dyn, sense_bias=sense_bias)
    check_drive_reachable(resp, cfg)
    n = cfg.noise
    return budget_from_response(dyn, resp, bw, n.thermomechanical, n.readout, n.drive_voltage)
