"""Allan-deviation plot whose labels show the same numbers as the printed/JSON result.

matplotlib with the non-interactive Agg canvas (no display needed).  The curve
is drawn in deg/h against tau in s (rad/s on a right-hand axis), with the ``ci_level``
band shaded, the fitted -1/2 and +1/2 lines, and the read-off points marked and annotated:

* N at tau = 1 s on the -1/2 line (sigma(1 s) = N numerically, IEEE 952);
* sigma_min at tau_B, annotated with B = sigma_min/0.664;
* K at tau = 3 s on the +1/2 line (sigma(3 s) = K numerically).

Every number in an annotation is produced by :func:`memsgyro_sim.analysis.allan.fmt_value`
from the very :class:`NoiseTerms` fields that ``to_dict()`` exports.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math
from typing import Dict, List, Optional, Tuple

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from memsgyro_sim.analysis.allan import (FLICKER_FACTOR, AllanResult, NoiseTerms, fmt_value,
                                         rad_s_to_deg_h)

__all__ = ['plot_allan', 'AllanPlotInfo']


@dataclass
class AllanPlotInfo:
    """What was drawn: output path, annotation texts and marked points (tau [s], sigma [deg/h])."""

    path: str
    annotations: Dict[str, str] = field(default_factory=dict)
    points_deg_h: Dict[str, Tuple[float, float]] = field(default_factory=dict)
    #: every text artist of the saved figure (annotations, notes), read back from the axes
    figure_texts: List[str] = field(default_factory=list)
    #: (x, y) data of every single-point marker line in the saved figure [s, deg/h]
    figure_markers: List[Tuple[float, float]] = field(default_factory=list)


def _arw_text(t: NoiseTerms) -> str:
    return ('N = %s rad/s/\u221aHz (two-sided) = %s \u00b0/\u221ah\n'
            '   [\u03c3(1 s) on \u2212\u00bd line]'
            % (fmt_value(t.arw_rad_s_rthz), fmt_value(t.arw_deg_rth)))


def _bi_text(t: NoiseTerms) -> str:
    return ('B = \u03c3_min/0.664 = %s rad/s = %s \u00b0/h\n   at \u03c4 = %s s'
            % (fmt_value(t.bias_instability_rad_s), fmt_value(t.bias_instability_deg_h),
               fmt_value(t.bias_instability_tau_s)))


def _rrw_text(t: NoiseTerms) -> str:
    return ('K = %s rad/s\u00b2/\u221aHz = %s \u00b0/h/\u221ah\n'
            '   [\u03c3(3 s) on +\u00bd line]'
            % (fmt_value(t.rate_random_walk_rad_s2_rthz),
               fmt_value(t.rate_random_walk_deg_h_rth)))


def _placement(taus: np.ndarray, tau: float, dx: float, dy: float) -> dict:
    """Annotation offset [points] and alignment that keep the text inside the axes.

    Points in the right 40 % of the (log) tau range get their text to the left.
    """
    lo, hi = np.log10(taus[0]), np.log10(taus[-1])
    if hi > lo and (np.log10(tau) - lo) / (hi - lo) > 0.6:
        return {'xytext': (-abs(dx), dy), 'ha': 'right'}
    return {'xytext': (dx, dy), 'ha': 'left'}


def _mark(ax, info: 'AllanPlotInfo', taus, key: str, pt, text: str, marker, text_color: str,
          offset) -> None:
    """Mark a read-off point, record it in `info`, and label it with `text`."""
    symbol, size, color = marker
    ax.plot(*pt, symbol, color=color, markersize=size, markeredgecolor='k', zorder=5)
    info.annotations[key] = text
    info.points_deg_h[key] = pt
    ax.annotate(text, pt, **_placement(taus, pt[0], *offset), textcoords='offset points',
                fontsize=8, color=text_color, bbox=dict(boxstyle='round', fc='w', alpha=0.85),
                arrowprops=dict(arrowstyle='-', color=text_color))


_RAD_S_PER_DEG_H = math.pi / 180.0 / 3600.0


def _not_identified(symbol: str, bound: Optional[float], unit_: str) -> str:
    """The legend line of a term the data do not show: its bound, if the data give one."""
    if bound is None:
        return f'{symbol} not identified (no bound: too few points)'
    return f'{symbol} not identified: \u2264 {fmt_value(bound)} {unit_}'


def plot_allan(result: AllanResult, terms: NoiseTerms, path: str, title: str = '',
               dpi: int = 120) -> AllanPlotInfo:
    """Write a log-log Allan deviation plot [deg/h vs s, rad/s on the right] as PNG to
    ``path``; return what was drawn.

    Lines: sigma = N/sqrt(tau) (IEEE 952 white rate) and sigma = K sqrt(tau/3)
    (rate random walk), drawn over the whole tau range, solid over their fit
    region.  Terms that are None are listed in the legend box with their upper
    bound instead of being drawn.
    """
    fig = Figure(figsize=(8.0, 6.0))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    taus = result.taus_s
    y = np.array([rad_s_to_deg_h(v) for v in result.adev_rad_s])
    y_lo = np.array([rad_s_to_deg_h(v) for v in result.adev_low_rad_s])
    y_hi = np.array([rad_s_to_deg_h(v) for v in result.adev_high_rad_s])
    info = AllanPlotInfo(path=str(path))

    ax.fill_between(taus, y_lo, y_hi, color='tab:blue', alpha=0.25, linewidth=0,
                    label='%.1f %% CI (\u03c7\u00b2, %s EDF)'
                    % (100 * result.ci_level, result.edf_method))
    ax.loglog(taus, y, 'o-', color='tab:blue', markersize=3, linewidth=1.2,
              label='overlapping Allan deviation')
    t_line = np.logspace(np.log10(taus[0]), np.log10(taus[-1]), 200)
    notes = []

    if terms.arw_rad_s_rthz is not None:
        n = terms.arw_rad_s_rthz
        ax.loglog(t_line, rad_s_to_deg_h(n) / np.sqrt(t_line), '--', color='tab:green',
                  linewidth=1.0, label='\u2212\u00bd line (white rate noise)')
        t_fit = np.logspace(np.log10(terms.arw_fit_tau_min_s), np.log10(terms.arw_fit_tau_max_s))
        ax.loglog(t_fit, rad_s_to_deg_h(n) / np.sqrt(t_fit), '-', color='tab:green', linewidth=2.5,
                  alpha=0.6)
        pt = (1.0, rad_s_to_deg_h(n))
        _mark(ax, info, taus, 'arw', pt, _arw_text(terms), ('s', 9, 'tab:green'), 'darkgreen',
              (12, 12))
    else:
        notes.append(_not_identified('N', terms.arw_upper_bound_rad_s_rthz,
                                     'rad/s/\u221aHz'))

    if terms.rate_random_walk_rad_s2_rthz is not None:
        k = terms.rate_random_walk_rad_s2_rthz
        ax.loglog(t_line, rad_s_to_deg_h(k) * np.sqrt(t_line / 3.0), '--', color='tab:red',
                  linewidth=1.0, label='+\u00bd line (rate random walk)')
        t_fit = np.logspace(np.log10(terms.rrw_fit_tau_min_s), np.log10(terms.rrw_fit_tau_max_s))
        ax.loglog(t_fit, rad_s_to_deg_h(k) * np.sqrt(t_fit / 3.0), '-', color='tab:red',
                  linewidth=2.5, alpha=0.6)
        pt = (3.0, rad_s_to_deg_h(k))
        _mark(ax, info, taus, 'rrw', pt, _rrw_text(terms), ('D', 8, 'tab:red'), 'darkred',
              (12, -36))
    else:
        notes.append(_not_identified('K', terms.rate_random_walk_upper_bound_rad_s2_rthz,
                                     'rad/s\u00b2/\u221aHz'))

    if terms.bias_instability_rad_s is not None:
        s_min = terms.bias_instability_rad_s * FLICKER_FACTOR
        pt = (terms.bias_instability_tau_s, rad_s_to_deg_h(s_min))
        _mark(ax, info, taus, 'bias_instability', pt, _bi_text(terms),
              ('o', 10, 'tab:orange'), 'saddlebrown', (-40, 28))
    else:
        notes.append(_not_identified('B', terms.bias_instability_upper_bound_rad_s, 'rad/s'))

    if notes:
        info.annotations['not_identified'] = '\n'.join(notes)
        ax.text(0.02, 0.02, info.annotations['not_identified'], transform=ax.transAxes,
                fontsize=8, va='bottom', ha='left',
                bbox=dict(boxstyle='round', fc='lightyellow', alpha=0.9))
    ax.set_xlabel('averaging time \u03c4 [s]')
    ax.set_ylabel('Allan deviation \u03c3(\u03c4) [\u00b0/h]')
    si = ax.secondary_yaxis('right', functions=(lambda v: v * _RAD_S_PER_DEG_H,
                                                lambda v: v / _RAD_S_PER_DEG_H))
    si.set_ylabel('\u03c3(\u03c4) [rad/s]')
    ax.set_title(title or ('Allan deviation, %s samples at %s Hz (IEEE 952, two-sided PSD)'
                           % (result.n_samples, fmt_value(result.sample_rate_hz))), fontsize=10)
    ax.grid(True, which='both', alpha=0.3)
    ax.legend(loc='upper right', fontsize=8)
    fig.tight_layout()
    fig.savefig(str(path), format='png', dpi=dpi)
    info.figure_texts = [t.get_text() for t in ax.texts]
    for line in ax.get_lines():
        xd, yd = line.get_xdata(), line.get_ydata()
        if len(xd) == 1:
            info.figure_markers.append((float(xd[0]), float(yd[0])))
    return info
