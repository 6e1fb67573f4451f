"""Allan-deviation noise statistics of a gyro rate record (IEEE Std 952-1997 conventions).

Pure numpy/scipy + ``allantools``; no ROS, no MCAP.  All quantities are SI:
rate in rad/s, tau in s, Allan deviation in rad/s.  Degree-based figures are
derived only at the reporting boundary and carry the unit in their name.

Conventions (see ``docs/noise.md``, section "Allan deviation and IEEE 952
conventions"):

* IEEE 952 uses the **two-sided** rate PSD.  A white rate noise of two-sided
  level N**2 [(rad/s)**2/Hz] has sigma(tau) = N / sqrt(tau); N is read at
  tau = 1 s and is the angle random walk (ARW) in rad/sqrt(s), numerically
  equal to rad/s/sqrt(Hz) *two-sided*.
* The one-sided rate noise density (what a spectrum analyser shows) is
  n = sqrt(2) * N  (``rate_noise_density_rad_s_rthz``).
* Kalibr's ``gyroscope_noise_density`` is the two-sided value N
  (see :mod:`memsgyro_sim.analysis.kalibr`).

Main entry points: :func:`overlapping_adev`, :func:`fit_noise_terms`,
:func:`mdr` and the unit helpers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Dict, List, Optional, Tuple

import allantools
import numpy as np
import scipy.optimize
import scipy.special
import scipy.stats
from allantools import ci as at_ci

__all__ = [
    'AllanResult',
    'NoiseTerms',
    'ONE_SIGMA_CI',
    'FLICKER_FACTOR',
    'overlapping_adev',
    'fit_noise_terms',
    'mdr',
    'rad_s_to_deg_h',
    'arw_rad_rts_to_deg_rth',
    'arw_deg_rth_to_rad_rts',
    'rrw_rad_s2_rthz_to_deg_h_rth',
    'two_sided_to_one_sided_density',
    'one_sided_to_two_sided_density',
    'fmt_value',
]

#: Two-sided 1-sigma coverage, erf(1/sqrt(2)) = 0.6827 (normal distribution).
ONE_SIGMA_CI = float(scipy.special.erf(1.0 / math.sqrt(2.0)))

#: sigma_flat / B for flicker rate noise, sqrt(2 ln2 / pi) = 0.6643 (IEEE 952 Annex C).
FLICKER_FACTOR = math.sqrt(2.0 * math.log(2.0) / math.pi)

_RAD2DEG = 180.0 / math.pi
_S_PER_H = 3600.0

#: Half width [decades] of the window for the local log-log slope.
SLOPE_WINDOW_DECADES = 0.25
#: A tau belongs to a "-1/2" ("+1/2") region when its local slope is within this
#: distance of -1/2 (+1/2); 0.1 means the other terms carry at most ~20 % of the
#: Allan variance there.  For -1/2 the measured slope's spread must be below it too.
SLOPE_TOLERANCE = 0.1
#: The flat (bias-instability) region is looser: |model slope| below this.
FLAT_SLOPE_TOLERANCE = 0.25
#: Minimum number of consecutive taus for a -1/2 or +1/2 line fit.
MIN_LINE_POINTS = 3
#: The bias-instability minimum is searched only among flat-region taus with at
#: least this EDF (1-sigma ~ +-13 % on sigma): the minimum of a noisy curve is
#: biased low, and the long-tau points with a handful of averages dominate it.
MIN_EDF_BIAS_INSTABILITY = 30.0
#: Relative systematic floor in the line-fit weights (see _line_fit).
LINE_FIT_SYSTEMATIC = 0.02
#: One-sided confidence of the limits used in the nested-model significance tests.
SIGNIFICANCE_LEVEL = 0.95


# --------------------------------------------------------------------------- units

def rad_s_to_deg_h(x_rad_s: float) -> float:
    """Rate rad/s -> deg/h: x * 180/pi * 3600 (definition of the units)."""
    return x_rad_s * _RAD2DEG * _S_PER_H


def arw_rad_rts_to_deg_rth(n_rad_rts: float) -> float:
    """ARW rad/sqrt(s) -> deg/sqrt(h): N * 180/pi * sqrt(3600) (IEEE 952 / physics.md s.5)."""
    return n_rad_rts * _RAD2DEG * math.sqrt(_S_PER_H)


def arw_deg_rth_to_rad_rts(n_deg_rth: float) -> float:
    """ARW deg/sqrt(h) -> rad/sqrt(s): N * pi/180 / 60 (inverse of arw_rad_rts_to_deg_rth)."""
    return n_deg_rth / (_RAD2DEG * math.sqrt(_S_PER_H))


def rrw_rad_s2_rthz_to_deg_h_rth(k: float) -> float:
    """RRW rad/s/sqrt(s) -> deg/h/sqrt(h): K * 180/pi * 3600**1.5 (unit definition)."""
    return k * _RAD2DEG * _S_PER_H ** 1.5


def two_sided_to_one_sided_density(n_two_sided: float) -> float:
    """Amplitude density two-sided -> one-sided: n = sqrt(2) N (S_1(f) = 2 S_2(f), f >= 0)."""
    return math.sqrt(2.0) * n_two_sided


def one_sided_to_two_sided_density(n_one_sided: float) -> float:
    """Amplitude density one-sided -> two-sided: N = n / sqrt(2) (physics.md s.5, IEEE 952)."""
    return n_one_sided / math.sqrt(2.0)


def mdr(rate_noise_density_one_sided: float, bandwidth_hz: float) -> float:
    """Minimum detectable rate [rad/s] = n * sqrt(BW), n the ONE-SIDED density (physics.md s.5).

    ``rate_noise_density_one_sided`` in rad/s/sqrt(Hz) (one-sided, i.e.
    ``NoiseTerms.rate_noise_density_rad_s_rthz`` = sqrt(2) * ARW), ``bandwidth_hz``
    the (noise-equivalent, brick-wall) measurement bandwidth in Hz.  This is the
    1-sigma rate noise over that bandwidth.  Equivalent form: MDR = N sqrt(2 BW)
    with N the IEEE 952 (two-sided) ARW.
    """
    n = float(rate_noise_density_one_sided)
    bw = float(bandwidth_hz)
    if not (np.isfinite(n) and n >= 0.0):
        raise ValueError('rate_noise_density_one_sided must be finite and >= 0, got %r' % n)
    if not (np.isfinite(bw) and bw > 0.0):
        raise ValueError('bandwidth_hz must be finite and > 0, got %r' % bw)
    return n * math.sqrt(bw)


def fmt_value(x: Optional[float]) -> str:
    """Format a reported number with 4 significant digits (shared by JSON summary and plot)."""
    if x is None:
        return 'n/a'
    return '%.4g' % x


# --------------------------------------------------------------------------- results

@dataclass
class AllanResult:
    """Overlapping Allan deviation of a rate record with per-tau confidence intervals.

    Arrays are aligned per tau.  ``adev_low/high`` bound a ``ci_level`` (default
    68.27 %, 1-sigma) chi-squared interval, NIST SP 1065 eq. (45), with the
    equivalent degrees of freedom ``edf`` from Greenhall & Riley (2004) for the
    per-tau noise type ``noise_alpha`` (exponent of the rate PSD, S ~ f**alpha).
    """

    taus_s: np.ndarray
    adev_rad_s: np.ndarray
    adev_low_rad_s: np.ndarray
    adev_high_rad_s: np.ndarray
    edf: np.ndarray
    noise_alpha: np.ndarray
    n_terms: np.ndarray
    sample_rate_hz: float
    n_samples: int
    ci_level: float = ONE_SIGMA_CI
    edf_method: str = 'greenhall'
    estimator: str = 'overlapping Allan deviation (allantools.oadev, data_type=freq)'

    @property
    def duration_s(self) -> float:
        """Record length T = N / fs [s]."""
        return self.n_samples / self.sample_rate_hz

    def to_dict(self) -> Dict[str, object]:
        """JSON-serialisable dict with unit-suffixed keys."""
        return {
            'estimator': self.estimator,
            'sample_rate_hz': float(self.sample_rate_hz),
            'n_samples': int(self.n_samples),
            'duration_s': float(self.duration_s),
            'ci_level': float(self.ci_level),
            'edf_method': self.edf_method,
            'taus_s': [float(v) for v in self.taus_s],
            'adev_rad_s': [float(v) for v in self.adev_rad_s],
            'adev_low_rad_s': [float(v) for v in self.adev_low_rad_s],
            'adev_high_rad_s': [float(v) for v in self.adev_high_rad_s],
            'adev_deg_h': [rad_s_to_deg_h(float(v)) for v in self.adev_rad_s],
            'edf': [float(v) for v in self.edf],
            'noise_alpha': [int(v) for v in self.noise_alpha],
            'n_terms': [int(v) for v in self.n_terms],
        }


@dataclass
class NoiseTerms:
    """IEEE 952 noise figures read from an Allan deviation.

    Every figure is ``None`` when it is not identifiable in the data; then the
    matching ``*_reason`` says why and ``*_upper_bound_*`` gives the bound the
    data do support (from the 1-sigma upper CI limit of the Allan deviation).
    ``*_low_*``/``*_high_*`` are 1-sigma (``ci_level``) intervals.
    """

    # angle random walk, white rate noise, -1/2 slope, read at tau = 1 s
    arw_rad_s_rthz: Optional[float] = None
    arw_low_rad_s_rthz: Optional[float] = None
    arw_high_rad_s_rthz: Optional[float] = None
    arw_deg_rth: Optional[float] = None
    rate_noise_density_rad_s_rthz: Optional[float] = None
    arw_fit_tau_min_s: Optional[float] = None
    arw_fit_tau_max_s: Optional[float] = None
    arw_upper_bound_rad_s_rthz: Optional[float] = None
    arw_reason: Optional[str] = None
    # bias instability, flicker rate noise, minimum of the flat region
    bias_instability_rad_s: Optional[float] = None
    bias_instability_low_rad_s: Optional[float] = None
    bias_instability_high_rad_s: Optional[float] = None
    bias_instability_deg_h: Optional[float] = None
    bias_instability_tau_s: Optional[float] = None
    bias_instability_sigma_min_rad_s: Optional[float] = None
    bias_instability_upper_bound_rad_s: Optional[float] = None
    bias_instability_reason: Optional[str] = None
    # rate random walk, +1/2 slope, read at tau = 3 s
    rate_random_walk_rad_s2_rthz: Optional[float] = None
    rate_random_walk_low_rad_s2_rthz: Optional[float] = None
    rate_random_walk_high_rad_s2_rthz: Optional[float] = None
    rate_random_walk_deg_h_rth: Optional[float] = None
    rrw_fit_tau_min_s: Optional[float] = None
    rrw_fit_tau_max_s: Optional[float] = None
    rate_random_walk_upper_bound_rad_s2_rthz: Optional[float] = None
    rate_random_walk_reason: Optional[str] = None
    # bookkeeping
    ci_level: float = ONE_SIGMA_CI
    convention: str = ('IEEE Std 952-1997, two-sided PSD: sigma(1 s) = N (ARW), '
                       'one-sided density n = sqrt(2) N, B = sigma_min/0.664, '
                       'sigma(3 s) = K (RRW)')

    def to_dict(self) -> Dict[str, object]:
        """JSON-serialisable dict; keys carry their unit (``_rad_s``, ``_deg_h`` ...)."""
        out: Dict[str, object] = {}
        for name in self.__dataclass_fields__:
            val = getattr(self, name)
            if isinstance(val, (np.floating, np.integer)):
                val = float(val)
            out[name] = val
        return out

    def summary(self) -> str:
        """Human-readable lines; numbers use :func:`fmt_value`, the same as the plot labels."""
        lines = ['Allan-deviation noise terms (%s)' % self.convention]
        if self.arw_rad_s_rthz is not None:
            lines.append('  ARW N = %s rad/s/sqrt(Hz) [two-sided] = %s deg/sqrt(h); '
                         'one-sided rate noise density n = %s rad/s/sqrt(Hz)'
                         % (fmt_value(self.arw_rad_s_rthz), fmt_value(self.arw_deg_rth),
                            fmt_value(self.rate_noise_density_rad_s_rthz)))
        else:
            lines.append('  ARW: not identified (%s); N <= %s rad/s/sqrt(Hz)'
                         % (self.arw_reason, fmt_value(self.arw_upper_bound_rad_s_rthz)))
        if self.bias_instability_rad_s is not None:
            lines.append('  bias instability B = %s rad/s = %s deg/h at tau = %s s'
                         % (fmt_value(self.bias_instability_rad_s),
                            fmt_value(self.bias_instability_deg_h),
                            fmt_value(self.bias_instability_tau_s)))
        else:
            lines.append('  bias instability: not identified (%s); B <= %s rad/s'
                         % (self.bias_instability_reason,
                            fmt_value(self.bias_instability_upper_bound_rad_s)))
        if self.rate_random_walk_rad_s2_rthz is not None:
            lines.append('  RRW K = %s rad/s^2/sqrt(Hz) = %s deg/h/sqrt(h)'
                         % (fmt_value(self.rate_random_walk_rad_s2_rthz),
                            fmt_value(self.rate_random_walk_deg_h_rth)))
        else:
            lines.append('  RRW: not identified (%s); K <= %s rad/s^2/sqrt(Hz)'
                         % (self.rate_random_walk_reason,
                            fmt_value(self.rate_random_walk_upper_bound_rad_s2_rthz)))
        return '\n'.join(lines)


# --------------------------------------------------------------------------- ADEV

def default_taus(n_samples: int, sample_rate_hz: float, points_per_decade: int = 10,
                 max_tau_fraction: float = 0.1) -> np.ndarray:
    """Log-spaced taus [s]: m = round(10**(k/ppd)), 1 <= m <= max_tau_fraction * N, unique."""
    m_max = max(1, int(math.floor(max_tau_fraction * n_samples)))
    k_max = int(math.floor(points_per_decade * math.log10(m_max) + 1e-9))
    m = np.unique(np.round(10.0 ** (np.arange(k_max + 1) / float(points_per_decade))))
    m = m[(m >= 1) & (m <= m_max)]
    return m / float(sample_rate_hz)


def _alpha_from_slope(slope: np.ndarray, precise: Optional[np.ndarray] = None) -> np.ndarray:
    """Rate-PSD exponent alpha from ADEV slope mu/2: sigma^2 ~ tau^(-alpha-1) (SP 1065 tab. 6).

    alpha is clipped to [-2, 0] (the Greenhall EDF for the Allan variance needs
    alpha > -3); slopes below -0.75 (white/flicker PM, i.e. angle quantization)
    map to alpha = +2, but only where ``precise`` says the slope is well
    measured -- a noisy falling tail must not be given the huge white-PM EDF.
    """
    alpha = np.clip(np.round(-2.0 * slope - 1.0), -2, 0).astype(int)
    if precise is not None:
        alpha[(slope < -0.75) & precise] = 2
    return alpha


def _edf(alpha: int, m: int, n_phase: int) -> Tuple[float, str]:
    """EDF of the overlapping AVAR: Greenhall & Riley 2004 (allantools.ci.edf_greenhall, d=2).

    Falls back to the Stein/SP 1065 table-5 approximation (``edf_simple``) in the
    few corner cases Greenhall's algorithm does not implement.
    """
    try:
        e = float(at_ci.edf_greenhall(alpha=int(alpha), d=2, m=int(m), N=int(n_phase),
                                      overlapping=True, modified=False))
        if np.isfinite(e) and e > 0:
            return e, 'greenhall'
    except (NotImplementedError, AssertionError, ZeroDivisionError, ValueError):
        pass
    return float(at_ci.edf_simple(n_phase, m, int(alpha))), 'simple'


def overlapping_adev(rate: np.ndarray, sample_rate_hz: float, taus=None, *,
                     points_per_decade: int = 10, max_tau_fraction: float = 0.1,
                     ci_level: float = ONE_SIGMA_CI,
                     noise_alpha: Optional[int] = None) -> AllanResult:
    """Overlapping Allan deviation (IEEE 952 eq. C.1 / NIST SP 1065 eq. 11) of a rate record.

    Parameters
    ----------
    rate : 1-D array, angular rate in rad/s, uniformly sampled, no gaps/NaN.
    sample_rate_hz : sampling rate fs [Hz]; tau0 = 1/fs.
    taus : averaging times [s] (rounded to integer multiples m of tau0), or
        None for ``points_per_decade`` log-spaced values up to
        ``max_tau_fraction`` of the record (default N/10 samples).
    ci_level : coverage of the chi-squared interval (default 1-sigma, 68.27 %).
    noise_alpha : force one rate-PSD exponent for the EDF (0 white, -1 flicker,
        -2 random walk, +2 angle white); None identifies it per tau from the
        local log-log slope of the ADEV curve (:func:`local_slope`).

    Returns
    -------
    AllanResult with taus in s and Allan deviation and its CI in rad/s.
    """
    x = np.asarray(rate, dtype=float)
    if x.ndim != 1:
        raise ValueError('rate must be a 1-D array, got shape %r' % (x.shape,))
    if x.size < 32:
        raise ValueError('need at least 32 samples, got %d' % x.size)
    if not np.all(np.isfinite(x)):
        raise ValueError('rate contains NaN/inf; gaps are not supported (resample first)')
    if np.ptp(x) == 0.0:
        raise ValueError('rate is constant (%g rad/s): its Allan deviation is zero at every '
                         'tau, no noise to read' % x[0])
    fs = float(sample_rate_hz)
    if not (np.isfinite(fs) and fs > 0):
        raise ValueError('sample_rate_hz must be finite and > 0, got %r' % sample_rate_hz)
    if not (0.0 < ci_level < 1.0):
        raise ValueError('ci_level must be in (0, 1)')
    n = x.size
    if taus is None:
        taus_req = default_taus(n, fs, points_per_decade, max_tau_fraction)
    else:
        taus_req = np.atleast_1d(np.asarray(taus, dtype=float))
        m_req = np.round(taus_req * fs)
        # at least 3 overlapping second differences: N + 1 - 2m >= 3
        taus_req = np.unique(m_req[(m_req >= 1) & (m_req <= (n - 2) // 2)]) / fs
        if taus_req.size == 0:
            raise ValueError('no requested tau is within [1/fs, T/2]')
    taus_s, ad, _, ns = allantools.oadev(x, rate=fs, data_type='freq', taus=taus_req)
    taus_s = np.asarray(taus_s, dtype=float)
    ad = np.asarray(ad, dtype=float)
    ns = np.asarray(ns, dtype=float)
    m = np.round(taus_s * fs).astype(int)
    n_phase = n + 1  # allantools integrates freq to N+1 phase points

    methods = set()

    def edfs(alpha_arr: np.ndarray) -> np.ndarray:
        out = np.empty_like(ad)
        for i, (a_i, m_i) in enumerate(zip(alpha_arr, m)):
            out[i], meth = _edf(int(a_i), int(m_i), n_phase)
            methods.add(meth)
        return out

    if noise_alpha is not None:
        alpha = np.full(m.shape, int(noise_alpha), dtype=int)
    else:
        # noise ID from the local slope of the curve itself; pass 1 without white PM
        # gives EDFs for the slope spread, pass 2 admits white PM where it is precise
        slope = local_slope(taus_s, ad)[0]
        spread = local_slope(taus_s, ad, edfs(_alpha_from_slope(slope)))[1]
        methods.clear()
        alpha = _alpha_from_slope(slope, spread <= SLOPE_TOLERANCE)
    edf = edfs(alpha)
    lo = np.empty_like(ad)
    hi = np.empty_like(ad)
    for i in range(ad.size):
        lo[i], hi[i] = at_ci.confidence_interval(ad[i], edf[i], ci=ci_level)
    return AllanResult(taus_s=taus_s, adev_rad_s=ad, adev_low_rad_s=np.asarray(lo),
                       adev_high_rad_s=np.asarray(hi), edf=edf, noise_alpha=alpha,
                       n_terms=ns.astype(int), sample_rate_hz=fs, n_samples=n,
                       ci_level=float(ci_level),
                       edf_method='+'.join(sorted(methods)))


# --------------------------------------------------------------------------- reading

def local_slope(taus: np.ndarray, adev: np.ndarray, edf: Optional[np.ndarray] = None,
                half_width_decades: float = SLOPE_WINDOW_DECADES
                ) -> Tuple[np.ndarray, np.ndarray]:
    """Local log-log slope d ln(sigma)/d ln(tau) of the measured curve and its 1-sigma spread.

    Least-squares slope over the points within +-``half_width_decades`` of each
    tau (at least the two neighbours).  The spread uses var(ln sigma_hat) =
    1/(2 edf) (chi-squared, small-error limit) and treats the points as
    independent, which overstates it (neighbouring taus are positively
    correlated), i.e. it errs on the strict side when used as a quality cut.
    """
    lt = np.log(taus)
    ly = np.log(adev)
    var_ly = np.zeros_like(ly) if edf is None else 1.0 / (2.0 * np.maximum(edf, 0.5))
    lt10 = np.log10(taus)
    slope = np.empty_like(ly)
    spread = np.empty_like(ly)
    n = taus.size
    for i in range(n):
        idx = np.flatnonzero(np.abs(lt10 - lt10[i]) <= half_width_decades + 1e-12)
        lo_i, hi_i = max(0, min(idx.min(), i - 1)), min(n - 1, max(idx.max(), i + 1))
        sel = np.arange(lo_i, hi_i + 1)
        dx = lt[sel] - lt[sel].mean()
        sxx = float(np.sum(dx * dx))
        slope[i] = float(np.sum(dx * (ly[sel] - ly[sel].mean())) / sxx)
        spread[i] = float(np.sqrt(np.sum(dx * dx * var_ly[sel])) / sxx)
    return slope, spread


def _longest_run(mask: np.ndarray) -> np.ndarray:
    """Indices of the longest contiguous True run of ``mask`` (empty if none)."""
    best: List[int] = []
    cur: List[int] = []
    for i, v in enumerate(mask):
        if v:
            cur.append(i)
            if len(cur) > len(best):
                best = list(cur)
        else:
            cur = []
    return np.array(best, dtype=int)


def _nearest(taus: np.ndarray, idx: np.ndarray, tau: float) -> int:
    """Index (into taus) of the region point nearest to ``tau`` in log tau."""
    return int(idx[np.argmin(np.abs(np.log(taus[idx] / tau)))])


def _line_fit(taus: np.ndarray, adev: np.ndarray, edf: np.ndarray, idx: np.ndarray,
              slope: float, tau_read: float, other_var: np.ndarray) -> float:
    """Fixed-slope line sigma = A (tau/tau_read)**slope through the region, value A at tau_read.

    IEEE 952 Annex C: N = sigma(1 s) on the slope -1/2 line, K = sigma(3 s) on +1/2.
    Weighted mean of ln(sigma_i') - slope ln(tau_i/tau_read), where
    sigma_i'^2 = sigma_i^2 - other_var_i removes the (<= ~20 %) share of the
    other identified line inside the region (capped at half the measured
    variance), so a region edge near a crossover does not bias the line.
    Weights 1/(1/(2 edf_i) + eps^2): chi-squared variance of ln sigma_hat plus a
    ``LINE_FIT_SYSTEMATIC`` floor so that the huge-EDF shortest taus (most exposed
    to sampling/filter effects) do not outvote the rest of the region.
    """
    var = adev[idx] ** 2
    var = var - np.clip(other_var[idx], 0.0, 0.5 * var)
    v = 0.5 * np.log(var) - slope * np.log(taus[idx] / tau_read)
    w = 1.0 / (1.0 / (2.0 * edf[idx]) + LINE_FIT_SYSTEMATIC ** 2)
    return float(np.exp(np.sum(w * v) / np.sum(w)))


def _bound(adev: np.ndarray, edf: np.ndarray, p: float) -> np.ndarray:
    """Confidence limit sigma sqrt(edf / chi2_p(edf)) (SP 1065 eq. 45): lower for p > 1/2."""
    return adev * np.sqrt(edf / scipy.stats.chi2.ppf(p, edf))


def _rejects(pred: np.ndarray, lo: np.ndarray, hi: np.ndarray, idx: np.ndarray) -> bool:
    """True if the model ``pred`` leaves the [lo, hi] band of the measurement at some idx."""
    return bool(np.any((pred[idx] < lo[idx]) | (pred[idx] > hi[idx])))


# Power-law Allan-variance model, sigma^2(tau) = sum_p c_p tau^p (IEEE 952 Annex C, eq. C.11):
#   p=-2 quantization 3 Q^2/tau^2, p=-1 white rate N^2/tau, p=0 flicker (0.664 B)^2,
#   p=+1 rate random walk K^2 tau/3, p=+2 rate ramp R^2 tau^2/2.
_POWERS = np.array([-2, -1, 0, 1, 2])
_I_WHITE, _I_FLICKER, _I_RRW, _I_RAMP = 1, 2, 3, 4


def _fit_power_law(taus: np.ndarray, adev: np.ndarray, edf: np.ndarray,
                   use: Optional[np.ndarray] = None, n_iter: int = 5) -> np.ndarray:
    """Non-negative weighted LSQ of sigma^2 = sum_p c_p tau^p (IEEE 952 eq. C.11), IRLS.

    Relative residuals (sigma_hat^2 - model)/model weighted by
    1/sqrt(2/edf + (2 eps)^2): var(sigma_hat^2)/sigma^4 = 2/edf (chi-squared) plus
    the ``LINE_FIT_SYSTEMATIC`` floor.  ``use`` is a boolean mask of the power
    terms allowed (others forced to 0).  Only used to classify regions and to
    test significance, never reported as a figure.
    """
    use = np.ones(_POWERS.size, dtype=bool) if use is None else use
    avar = adev ** 2
    design = taus[:, None] ** _POWERS[None, use]
    sd = np.sqrt(2.0 / edf + (2.0 * LINE_FIT_SYSTEMATIC) ** 2)
    ref = avar.copy()
    sol = np.zeros(int(np.count_nonzero(use)))
    for _ in range(n_iter):
        w = 1.0 / (sd * ref)
        a = design * w[:, None]
        scale = np.linalg.norm(a, axis=0)
        scale[scale == 0] = 1.0
        sol = scipy.optimize.nnls(a / scale, avar * w)[0] / scale
        model = design @ sol
        if not np.all(model > 0):
            break
        ref = model
    coef = np.zeros(_POWERS.size)
    coef[use] = sol
    return coef


def _components(taus: np.ndarray, coef: np.ndarray) -> np.ndarray:
    """Per-term Allan variance c_p tau^p of the power-law model, shape (5, ntau)."""
    return coef[:, None] * taus[None, :] ** _POWERS[:, None]


def _model_slope(comp: np.ndarray) -> np.ndarray:
    """Model ADEV slope d ln sigma/d ln tau = sum_p p c_p tau^p / (2 sigma^2) (power rule)."""
    tot = np.maximum(comp.sum(axis=0), np.finfo(float).tiny)
    return 0.5 * (_POWERS[:, None] * comp).sum(axis=0) / tot


def _without(taus, ad, edf, sel, drop: Tuple[int, ...]) -> np.ndarray:
    """Allan variance at all taus of the model refitted on ``sel`` without the terms ``drop``."""
    use = np.ones(_POWERS.size, dtype=bool)
    use[list(drop)] = False
    coef = _fit_power_law(taus[sel], ad[sel], edf[sel], use)
    return _components(taus, coef).sum(axis=0)


def fit_noise_terms(result: AllanResult, min_tau_s: Optional[float] = None,
                    max_tau_s: Optional[float] = None) -> NoiseTerms:
    """Read the IEEE 952 figures N (ARW), B (bias instability), K (RRW) off an Allan deviation.

    IEEE Std 952-1997 Annex C, reading on slope lines, plus explicit
    identifiability tests; a term the data do not show is None, with a reason
    and the upper bound the data support (from the 1-sigma upper CI limit).

    1. -1/2 region from the local slope of the *measured* curve
       (:func:`local_slope`): the longest run of >= ``MIN_LINE_POINTS`` taus with
       |s + 1/2| <= ``SLOPE_TOLERANCE`` where the slope is also measured to
       within ``SLOPE_TOLERANCE`` (so a few noisy long-tau points cannot fake a
       white region).  Shorter taus (e.g. shaped by an anti-alias/demodulation
       filter, which no power law describes) are excluded from the later steps.
    2. A non-negative power-law fit of the Allan variance (quantization, white,
       flicker, random walk, ramp; :func:`_fit_power_law`) classifies the rest:
       the flat region is where the flicker term is the largest and the model
       slope is within ``FLAT_SLOPE_TOLERANCE`` of 0; the +1/2 region is where
       the random-walk term is the largest and the slope is within
       ``SLOPE_TOLERANCE`` of +1/2.
    3. N: a -1/2 line sigma = N/sqrt(tau) fitted to the measured points of the
       -1/2 region, read at tau = 1 s; K: a +1/2 line sigma = K sqrt(tau/3) on
       the +1/2 region, read at tau = 3 s (:func:`_line_fit`).  Each line is
       corrected for the small share of the other *identified* terms inside its
       region (K line: the uncorrected -1/2 line; N line: the K line; both: the
       fitted flicker floor if B is identified).
    4. B = sigma_min/0.664, sigma_min the smallest *measured* sigma in the flat
       region among the taus with EDF >= ``MIN_EDF_BIAS_INSTABILITY``, with its
       tau (the IEEE 952 reading; not corrected for the other terms).
    5. Significance (nested models): K (B) is kept only if the model refitted
       *without* that term (for K: nor the ramp) leaves the band between the
       one-sided ``SIGNIFICANCE_LEVEL`` lower and upper limits of the measured
       sigma somewhere in its region -- e.g. a minimum that white + random walk
       alone reproduce is their crossover, not a bias-instability floor.

    CIs: the relative CI of the measured sigma at one region point: N at the
    point nearest to 1 s, K at the middle of its region (the +1/2 region
    usually starts well above 3 s, where the first point has a large EDF and its
    CI covered K in only 45 % of 40 white + RRW seeds; the middle: 88 %).  The
    EDF-weighted line is in fact more precise, but neighbouring taus are
    strongly correlated, so its formal error would be optimistic; the CI of a
    direct reading is the honest one.
    B: lower limit from the CI of sigma_min itself (sigma_min <= every sigma_i,
    so it is conservative), upper limit from the CI of the flat point where the
    fitted power-law model is lowest, a point chosen by the smooth fit and not
    by the noise.  The upper limit of sigma_min itself is pulled low with the
    minimum (coverage 48 % over 200 flicker seeds; with this choice 68 %).

    ``min_tau_s``/``max_tau_s`` restrict the taus used.
    """
    keep = np.ones(result.taus_s.size, dtype=bool)
    if min_tau_s is not None:
        keep &= result.taus_s >= min_tau_s
    if max_tau_s is not None:
        keep &= result.taus_s <= max_tau_s
    if np.count_nonzero(keep) < MIN_LINE_POINTS:
        why = ('record too short: %d tau(s) in the range used, %d needed for a slope line '
               '(taus go up to a tenth of the record)' % (np.count_nonzero(keep),
                                                          MIN_LINE_POINTS))
        return NoiseTerms(ci_level=result.ci_level, arw_reason=why,
                          bias_instability_reason=why, rate_random_walk_reason=why)
    taus = result.taus_s[keep]
    ad = result.adev_rad_s[keep]
    lo = result.adev_low_rad_s[keep]
    hi = result.adev_high_rad_s[keep]
    edf = result.edf[keep]
    lo_sig = _bound(ad, edf, SIGNIFICANCE_LEVEL)
    hi_sig = _bound(ad, edf, 1.0 - SIGNIFICANCE_LEVEL)
    terms = NoiseTerms(ci_level=result.ci_level)
    span = 'tau %s..%s s' % (fmt_value(float(taus[0])), fmt_value(float(taus[-1])))

    # ---- -1/2 region from the measured local slope
    slope, spread = local_slope(taus, ad, edf)
    arw_region = _longest_run((np.abs(slope + 0.5) <= SLOPE_TOLERANCE)
                              & (spread <= SLOPE_TOLERANCE))
    if arw_region.size < MIN_LINE_POINTS:
        terms.arw_reason = ('no slope -1/2 region of >= %d points in %s'
                            % (MIN_LINE_POINTS, span))
        terms.arw_upper_bound_rad_s_rthz = float(np.min(hi * np.sqrt(taus)))
        sel = np.ones(taus.size, dtype=bool)
    else:
        sel = np.arange(taus.size) >= arw_region[0]

    # ---- classify the rest with the power-law model
    coef = _fit_power_law(taus[sel], ad[sel], edf[sel])
    comp = _components(taus, coef)
    mslope = _model_slope(comp)
    largest = np.argmax(comp, axis=0)
    zero = np.zeros_like(taus)
    has_arw = arw_region.size >= MIN_LINE_POINTS
    # first -1/2 line without correction (only needed to correct the +1/2 line)
    n0 = _line_fit(taus, ad, edf, arw_region, -0.5, 1.0, zero) if has_arw else 0.0

    # ---- bias instability (minimum of the flat region), nested-model test
    flat = np.flatnonzero(sel & (largest == _I_FLICKER)
                          & (np.abs(mslope) <= FLAT_SLOPE_TOLERANCE))
    flat_ok = flat[edf[flat] >= MIN_EDF_BIAS_INSTABILITY]
    if flat.size and not flat_ok.size:
        terms.bias_instability_reason = (
            'flat region tau %s..%s s has no point with EDF >= %g (record too short to '
            'read its minimum)' % (fmt_value(float(taus[flat[0]])),
                                   fmt_value(float(taus[flat[-1]])), MIN_EDF_BIAS_INSTABILITY))
    elif flat.size == 0:
        i_min = int(np.argmin(ad))
        where = ('the curve is still falling at the longest tau' if i_min == ad.size - 1
                 else 'curve minimum %s rad/s at tau = %s s'
                 % (fmt_value(float(ad[i_min])), fmt_value(float(taus[i_min]))))
        terms.bias_instability_reason = (
            'no flat region (flicker the largest term, |slope| <= %g) in %s; %s'
            % (FLAT_SLOPE_TOLERANCE, span, where))
    else:
        i_min = int(flat_ok[np.argmin(ad[flat_ok])])
        pred = np.sqrt(_without(taus, ad, edf, sel, (_I_FLICKER,)))
        if not _rejects(pred, lo_sig, hi_sig, flat):
            terms.bias_instability_reason = (
                'flat region tau %s..%s s (minimum %s rad/s at %s s) is consistent (%g %% '
                'one-sided limits) with a fit without flicker noise, e.g. the -1/2 / +1/2 '
                'crossover' % (fmt_value(float(taus[flat[0]])), fmt_value(float(taus[flat[-1]])),
                               fmt_value(float(ad[i_min])), fmt_value(float(taus[i_min])),
                               100 * SIGNIFICANCE_LEVEL))
        else:
            s_min = float(ad[i_min])
            b_val = s_min / FLICKER_FACTOR
            terms.bias_instability_rad_s = b_val
            terms.bias_instability_low_rad_s = float(lo[i_min]) / FLICKER_FACTOR
            i_hi = int(flat_ok[np.argmin(comp.sum(axis=0)[flat_ok])])
            terms.bias_instability_high_rad_s = float(hi[i_hi]) / FLICKER_FACTOR
            terms.bias_instability_deg_h = rad_s_to_deg_h(b_val)
            terms.bias_instability_tau_s = float(taus[i_min])
            terms.bias_instability_sigma_min_rad_s = s_min
    if terms.bias_instability_rad_s is None:
        terms.bias_instability_upper_bound_rad_s = float(np.min(hi) / FLICKER_FACTOR)

    # ---- RRW (slope +1/2), nested-model test
    rrw_region = _longest_run(sel & (largest == _I_RRW)
                              & (np.abs(mslope - 0.5) <= SLOPE_TOLERANCE))
    k_val = 0.0
    if rrw_region.size < MIN_LINE_POINTS:
        terms.rate_random_walk_reason = ('no slope +1/2 region of >= %d points in %s'
                                         % (MIN_LINE_POINTS, span))
    else:
        pred = np.sqrt(_without(taus, ad, edf, sel, (_I_RRW, _I_RAMP)))
        if not _rejects(pred, lo_sig, hi_sig, rrw_region):
            terms.rate_random_walk_reason = (
                'slope +1/2 points at tau %s..%s s are consistent (%g %% one-sided limits) '
                'with a fit without random walk or ramp' % (
                    fmt_value(float(taus[rrw_region[0]])),
                    fmt_value(float(taus[rrw_region[-1]])), 100 * SIGNIFICANCE_LEVEL))
        else:
            other = n0 ** 2 / taus
            if terms.bias_instability_rad_s is not None:
                other = other + comp[_I_FLICKER]
            k_val = _line_fit(taus, ad, edf, rrw_region, +0.5, 3.0, other)
            best = int(rrw_region[rrw_region.size // 2])
            terms.rate_random_walk_rad_s2_rthz = k_val
            terms.rate_random_walk_low_rad_s2_rthz = k_val * float(lo[best] / ad[best])
            terms.rate_random_walk_high_rad_s2_rthz = k_val * float(hi[best] / ad[best])
            terms.rate_random_walk_deg_h_rth = rrw_rad_s2_rthz_to_deg_h_rth(k_val)
            terms.rrw_fit_tau_min_s = float(taus[rrw_region[0]])
            terms.rrw_fit_tau_max_s = float(taus[rrw_region[-1]])
    if terms.rate_random_walk_rad_s2_rthz is None:
        terms.rate_random_walk_upper_bound_rad_s2_rthz = float(np.min(hi * np.sqrt(3.0 / taus)))

    # ---- ARW line, corrected for the identified +1/2 line and flicker floor
    if has_arw:
        other = k_val ** 2 * taus / 3.0
        if terms.bias_instability_rad_s is not None:
            other = other + comp[_I_FLICKER]
        n_val = _line_fit(taus, ad, edf, arw_region, -0.5, 1.0, other)
        best = _nearest(taus, arw_region, 1.0)
        terms.arw_rad_s_rthz = n_val
        terms.arw_low_rad_s_rthz = n_val * float(lo[best] / ad[best])
        terms.arw_high_rad_s_rthz = n_val * float(hi[best] / ad[best])
        terms.arw_deg_rth = arw_rad_rts_to_deg_rth(n_val)
        terms.rate_noise_density_rad_s_rthz = two_sided_to_one_sided_density(n_val)
        terms.arw_fit_tau_min_s = float(taus[arw_region[0]])
        terms.arw_fit_tau_max_s = float(taus[arw_region[-1]])
    return terms
