"""Bias and scale factor of a gyro from a recorded run with rate steps (truth plateaus).

Model (IEEE Std 528-2019 "scale factor" and "bias", output-referred):

    y = SF * omega + b

y the output rate [rad/s], omega the recorded truth (applied frame rate) [rad/s], SF the
scale factor [(rad/s)/(rad/s), dimensionless; 1 for a perfectly scaled output] and b the
bias [rad/s], the output at zero input.

* The truth is interpolated linearly to the output stamps (``numpy.interp``); outside the
  truth's time span nothing is used.
* A *plateau* is a run of output samples over which the truth changes by at most
  tol = ``PLATEAU_REL_TOL * max|omega| + PLATEAU_ABS_TOL_RAD_S`` from sample to sample,
  from the first sample within ``PLATEAU_DRIFT_FACTOR`` tol of the run's last value (a
  smoothed step keeps its settled end; a slow ramp keeps almost nothing).
* Only its *settled* part is used: the first ``settle_s`` seconds after the plateau starts
  are dropped (default: the first half of the plateau, at most ``DEFAULT_MAX_SETTLE_S``),
  leaving at least ``MIN_SETTLED_SAMPLES``.
* SF and b are the least-squares line through all settled samples, i.e. the fit of the
  plateau means weighted by their durations T_k.  For white rate noise of IEEE 952 ARW N
  [rad/s/sqrt(Hz), two-sided] a T-second mean has variance N^2 / T (sigma_Allan(T) = N /
  sqrt(T), IEEE 952 Annex C), so the 1-sigma errors are the generalised-least-squares
  covariance N^2 (A^T diag(T) A)^-1 (A = [omega_k, 1]).
* With a single truth level: b alone if that level is zero (a zero-rate run), otherwise
  neither (SF and b cannot be separated); ``reason`` says which.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math
from typing import Dict, List, Optional, Tuple

import numpy as np

__all__ = ['DEFAULT_MAX_SETTLE_S', 'MIN_SETTLED_SAMPLES', 'PLATEAU_ABS_TOL_RAD_S',
           'PLATEAU_REL_TOL', 'Plateau', 'StepCalibration', 'fit_steps', 'settled_plateaus']

PLATEAU_REL_TOL = 1e-6
PLATEAU_ABS_TOL_RAD_S = 1e-12
#: A plateau's values stay within this many per-sample tolerances of its last value.
PLATEAU_DRIFT_FACTOR = 10.0
MIN_SETTLED_SAMPLES = 10
#: Default settling allowance [s]: half of each plateau, but no more than this.  A MEMS gyro's
#: output filter (bandwidths of 10..100 Hz, time constants <= 16 ms) settles well within it,
#: and midos_gyro's drive loop locks from rest within 0.15 s (docs/noise.md); slower
#: transients need ``settle_s``.
DEFAULT_MAX_SETTLE_S = 1.0


@dataclass
class Plateau:
    """Settled part of one constant-truth stretch, times relative to the first output sample."""

    start_index: int
    """[start_index, stop_index): indices of the settled samples in the output arrays."""
    stop_index: int
    start_s: float
    end_s: float
    truth_rad_s: float
    mean_output_rad_s: float
    residual_rad_s: Optional[float] = None
    """mean output - (SF truth + b), once the line is fitted."""

    @property
    def samples(self) -> int:
        return self.stop_index - self.start_index

    def to_dict(self) -> Dict[str, object]:
        return {**self.__dict__, 'samples': self.samples}


@dataclass
class StepCalibration:
    """Scale factor and bias from truth plateaus; None where the run does not determine them."""

    scale_factor: Optional[float] = None
    scale_factor_sigma: Optional[float] = None
    bias_rad_s: Optional[float] = None
    bias_sigma_rad_s: Optional[float] = None
    plateaus: List[Plateau] = field(default_factory=list)
    settle_s: Optional[float] = None
    """Seconds dropped at each plateau's start; None: the default (module docstring)."""
    reason: Optional[str] = None

    def to_dict(self) -> Dict[str, object]:
        return {'scale_factor': self.scale_factor, 'scale_factor_sigma': self.scale_factor_sigma,
                'bias_rad_s': self.bias_rad_s, 'bias_sigma_rad_s': self.bias_sigma_rad_s,
                'settle_s': self.settle_s, 'reason': self.reason,
                'plateaus': [p.to_dict() for p in self.plateaus]}


def _runs(w: np.ndarray, tol: float) -> List[slice]:
    """Maximal runs where |w[i] - w[i-1]| <= tol, each trimmed to its tail within drift
    factor * tol of its last value (a smooth approach keeps its end, a slow ramp ~nothing)."""
    breaks = np.flatnonzero(~(np.abs(np.diff(w)) <= tol)) + 1
    bounds = np.concatenate([[0], breaks, [w.size]])
    out = []
    for a, b in zip(bounds[:-1], bounds[1:]):
        far = np.flatnonzero(np.abs(w[a:b] - w[b - 1]) > PLATEAU_DRIFT_FACTOR * tol)
        a = a + (int(far[-1]) + 1 if far.size else 0)
        if b - a >= 2:
            out.append(slice(int(a), int(b)))
    return out


def settled_plateaus(t_s: np.ndarray, rate_rad_s: np.ndarray, truth_t_s: np.ndarray,
                     truth_rad_s: np.ndarray, settle_s: Optional[float] = None
                     ) -> Tuple[List[Plateau], Optional[str]]:
    """(settled plateaus, None) or ([], why there is none); see the module docstring.

    ``t_s`` must be sorted; ``settle_s`` >= 0 or None (the default allowance).
    """
    if settle_s is not None and not (math.isfinite(settle_s) and settle_s >= 0.0):
        raise ValueError(f'--settle must be a finite number of seconds >= 0, got {settle_s!r}')
    inside = np.flatnonzero((t_s >= truth_t_s[0]) & (t_s <= truth_t_s[-1]))
    if inside.size < MIN_SETTLED_SAMPLES:
        return [], 'the truth does not overlap the output in time'
    offset = int(inside[0])
    t = t_s[offset:inside[-1] + 1]
    y = rate_rad_s[offset:inside[-1] + 1]
    w = np.interp(t, truth_t_s, truth_rad_s)
    tol = PLATEAU_REL_TOL * float(np.max(np.abs(w))) + PLATEAU_ABS_TOL_RAD_S
    out = []
    for run in _runs(w, tol):
        length = t[run.stop - 1] - t[run.start]
        drop = min(0.5 * length, DEFAULT_MAX_SETTLE_S) if settle_s is None else settle_s
        a = run.start + int(np.searchsorted(t[run], t[run.start] + drop))
        if run.stop - a < MIN_SETTLED_SAMPLES:
            continue
        out.append(Plateau(start_index=offset + a, stop_index=offset + run.stop,
                           start_s=float(t[a]), end_s=float(t[run.stop - 1]),
                           truth_rad_s=float(np.mean(w[a:run.stop])),
                           mean_output_rad_s=float(np.mean(y[a:run.stop]))))
    if not out:
        after = ('' if settle_s is None else
                 ' after the settle time of %g s (--settle)' % settle_s)
        return [], ('no constant-truth plateau with >= %d settled samples%s'
                    % (MIN_SETTLED_SAMPLES, after))
    return out, None


def fit_steps(plateaus: List[Plateau], sample_rate_hz: float,
              arw_rad_s_rthz: Optional[float] = None,
              settle_s: Optional[float] = None) -> StepCalibration:
    """Fit y = SF omega + b through the plateau means (see the module docstring).

    ``arw_rad_s_rthz`` is the IEEE 952 (two-sided) ARW N used for the 1-sigma errors
    (None: no errors); ``settle_s`` is only recorded.
    """
    if not plateaus:
        raise ValueError('fit_steps needs at least one plateau')
    cal = StepCalibration(plateaus=list(plateaus), settle_s=settle_s)
    omega = np.array([p.truth_rad_s for p in plateaus])
    ybar = np.array([p.mean_output_rad_s for p in plateaus])
    dur = np.array([p.samples for p in plateaus]) / float(sample_rate_hz)
    tol = PLATEAU_REL_TOL * float(np.max(np.abs(omega))) + PLATEAU_ABS_TOL_RAD_S
    if np.ptp(omega) > PLATEAU_DRIFT_FACTOR * tol:
        design = np.column_stack([omega, np.ones_like(omega)])
    elif np.max(np.abs(omega)) <= PLATEAU_DRIFT_FACTOR * PLATEAU_ABS_TOL_RAD_S:
        design = np.ones((omega.size, 1))
        cal.reason = 'one truth level, zero rate: bias only, no scale factor'
    else:
        cal.reason = ('one non-zero truth level (%.6g rad/s): scale factor and bias cannot be '
                      'separated' % omega[0])
        return cal
    normal = design.T @ (dur[:, None] * design)
    theta = np.linalg.solve(normal, design.T @ (dur * ybar))
    sigma = (None if arw_rad_s_rthz is None
             else arw_rad_s_rthz * np.sqrt(np.diag(np.linalg.inv(normal))))
    if design.shape[1] == 2:
        cal.scale_factor, cal.bias_rad_s = float(theta[0]), float(theta[1])
        if sigma is not None:
            cal.scale_factor_sigma, cal.bias_sigma_rad_s = float(sigma[0]), float(sigma[1])
    else:
        cal.bias_rad_s = float(theta[0])
        cal.bias_sigma_rad_s = None if sigma is None else float(sigma[0])
    for p, r in zip(cal.plateaus, ybar - design @ theta):
        p.residual_rad_s = float(r)
    return cal
