"""Plot of a recorded run's rate output against its truth over time (PNG, Agg canvas).

Top: output and truth [rad/s] against time [s] from the first sample, with the settled
plateau means used for the scale-factor fit marked.  Bottom: output - truth [rad/s] with the
fitted error line (SF - 1) * truth + b, its y range that of the settled samples (the
transients at the steps are clipped), and a box with SF and b printed by
:func:`memsgyro_sim.analysis.allan.fmt_value` (the same digits as the table).  Records longer
than ``MAX_POINTS`` are drawn as block means, and the legend says over how many samples.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math
from pathlib import Path
from typing import List, Optional, Tuple

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from memsgyro_sim.analysis.allan import fmt_value, rad_s_to_deg_h
from memsgyro_sim.analysis.recorded_run import RecordedRun
from memsgyro_sim.analysis.step_calibration import StepCalibration

__all__ = ['MAX_POINTS', 'RatePlotInfo', 'plot_rate_vs_truth']

#: Most points drawn per curve; longer records are block-averaged.
MAX_POINTS = 20000


@dataclass
class RatePlotInfo:
    """What was drawn: output path, every text artist, the block length of the curves."""

    path: str
    figure_texts: List[str] = field(default_factory=list)
    block_samples: int = 1


def _blocks(t: np.ndarray, y: np.ndarray) -> Tuple[np.ndarray, np.ndarray, int]:
    """Block means of (t, y) with at most MAX_POINTS blocks; (t, y, samples per block)."""
    k = max(1, int(math.ceil(t.size / MAX_POINTS)))
    n = (t.size // k) * k
    if k == 1:
        return t, y, 1
    return t[:n].reshape(-1, k).mean(axis=1), y[:n].reshape(-1, k).mean(axis=1), k


def _fit_text(cal: StepCalibration) -> str:
    sf = fmt_value(cal.scale_factor)
    b = fmt_value(cal.bias_rad_s)
    b_deg = fmt_value(None if cal.bias_rad_s is None else rad_s_to_deg_h(cal.bias_rad_s))
    text = f'scale factor SF = {sf}\nbias b = {b} rad/s = {b_deg} \u00b0/h'
    if cal.reason:
        text += f'\n({cal.reason})'
    return text


def plot_rate_vs_truth(run: RecordedRun, cal: Optional[StepCalibration], path: Path,
                       title: str = '', dpi: int = 120) -> RatePlotInfo:
    """Write the output-against-truth PNG to ``path`` (see the module docstring)."""
    has_truth = run.truth_t_s is not None
    fig = Figure(figsize=(11.0, 7.0 if has_truth else 4.5), layout='constrained')
    FigureCanvasAgg(fig)
    axes = fig.subplots(2 if has_truth else 1, 1, sharex=True, squeeze=False)[:, 0]
    top = axes[0]
    tb, yb, k = _blocks(run.t_s, run.rate_rad_s)
    label = 'output' if k == 1 else f'output (mean of {k} samples)'
    top.plot(tb, yb, '-', color='tab:blue', linewidth=0.8, alpha=0.8,
             label=f'{label}, {run.topic} {run.axis}')
    info = RatePlotInfo(path=str(path), block_samples=k)
    if has_truth:
        top.plot(run.truth_t_s, run.truth_rad_s, '-', color='k', linewidth=1.4,
                 label=f'truth, {run.truth_topic} {run.axis}', drawstyle='steps-post')
        bottom = axes[1]
        w = np.interp(run.t_s, run.truth_t_s, run.truth_rad_s)
        inside = (run.t_s >= run.truth_t_s[0]) & (run.t_s <= run.truth_t_s[-1])
        te, ee, _ = _blocks(run.t_s[inside], (run.rate_rad_s - w)[inside])
        bottom.plot(te, ee, '-', color='tab:blue', linewidth=0.8, alpha=0.8,
                    label='output \u2212 truth' + ('' if k == 1 else f' (mean of {k} samples)'))
        if cal is not None and cal.plateaus:
            mid = [0.5 * (p.start_s + p.end_s) for p in cal.plateaus]
            top.plot(mid, [p.mean_output_rad_s for p in cal.plateaus], 'o', color='tab:orange',
                     markeredgecolor='k', zorder=5, label='settled plateau mean (fitted)')
            for p in cal.plateaus:
                for ax in axes:
                    ax.axvspan(p.start_s, p.end_s, color='tab:orange', alpha=0.12, linewidth=0)
        if cal is not None and cal.bias_rad_s is not None:
            sf = 1.0 if cal.scale_factor is None else cal.scale_factor
            bottom.plot(run.truth_t_s, (sf - 1.0) * run.truth_rad_s + cal.bias_rad_s, '-',
                        color='tab:red', linewidth=1.5, drawstyle='steps-post',
                        label='fit: (SF \u2212 1)\u00b7truth + b')
        if cal is not None:
            bottom.text(0.01, 0.97, _fit_text(cal), transform=bottom.transAxes, fontsize=9,
                        va='top', ha='left', bbox=dict(boxstyle='round', fc='w', alpha=0.9))
        if cal is not None and cal.plateaus:
            settled = np.concatenate([(run.rate_rad_s - w)[p.start_index:p.stop_index]
                                      for p in cal.plateaus])
            lo, hi = float(settled.min()), float(settled.max())
            pad = 0.15 * (hi - lo) + 1e-12
            bottom.set_ylim(lo - pad, hi + 2.5 * pad)
            bottom.set_title('y range: the settled samples (step transients clipped)',
                             fontsize=8, loc='right')
        bottom.set_ylabel('output \u2212 truth [rad/s]')
        bottom.grid(True, alpha=0.3)
        bottom.legend(loc='upper left', bbox_to_anchor=(1.01, 1.0), fontsize=8)
    else:
        top.text(0.01, 0.97, 'no truth topic recorded: no bias or scale factor',
                 transform=top.transAxes, fontsize=9, va='top', ha='left',
                 bbox=dict(boxstyle='round', fc='lightyellow', alpha=0.9))
    top.set_ylabel('angular rate [rad/s]')
    top.grid(True, alpha=0.3)
    top.legend(loc='upper left', bbox_to_anchor=(1.01, 1.0), fontsize=8)
    axes[-1].set_xlabel('time since the first sample [s]')
    fig.suptitle(title or f'{run.topic}: output against truth', fontsize=10)
    fig.savefig(str(path), format='png', dpi=dpi)
    info.figure_texts = [t.get_text() for ax in axes for t in ax.texts]
    return info
