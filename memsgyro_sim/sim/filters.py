"""Low-pass filters of the electronics: designed by scipy, run sample by sample compiled.

scipy.signal designs the Butterworth sections; the per-sample update has to run inside the
compiled step loop (one sample per integrator step, interleaved with the physics), where
scipy's sosfilt cannot be called, so the transposed direct-form II biquad is written here.
"""

from __future__ import annotations

import numpy as np
from scipy.signal import butter

from memsgyro_sim.jit import kernel


def butter_sos(order: int, corner_hz: float, rate_hz: float) -> np.ndarray:
    """Second-order sections (n, 6) of a digital Butterworth low-pass (bilinear transform)."""
    if not 0 < corner_hz < rate_hz / 2:
        raise ValueError(f'filter corner {corner_hz} Hz must lie in (0, {rate_hz / 2:g}) Hz '
                         f'(half the integrator step rate)')
    return butter(order, corner_hz, btype='low', fs=rate_hz, output='sos')


def butterworth_enbw(order: int, corner_hz: float) -> float:
    """Equivalent noise bandwidth [Hz] of an analog Butterworth low-pass of that order.

    ENBW = f_c (pi / 2n) / sin(pi / 2n) (e.g. Motchenbacher & Connelly, Low-Noise
    Electronic System Design, 1993, table 1-1: 1.11 f_c for n = 2, 1.026 f_c for n = 4).
    """
    a = np.pi / (2 * order)
    return corner_hz * a / np.sin(a)


@kernel
def sos_step(sos, z, x):
    """Filter one sample x through the sections; z (n, 2) holds the state, updated in place."""
    for k in range(sos.shape[0]):
        b0, b1, b2, a1, a2 = sos[k, 0], sos[k, 1], sos[k, 2], sos[k, 4], sos[k, 5]
        y = b0 * x + z[k, 0]
        z[k, 0] = b1 * x - a1 * y + z[k, 1]
        z[k, 1] = b2 * x - a2 * y
        x = y
    return x
