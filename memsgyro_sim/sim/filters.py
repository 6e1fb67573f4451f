"""Low-pass filters of the electronics: Butterworth sections, run sample by sample compiled.

The sections are designed here, not by scipy.signal.butter: importing scipy.signal (and the
scipy.stats it pulls in) took 0.45-0.9 s of a gyro's ~2.3 s start-up, for a closed form of
a dozen lines (tests/test_filters.py checks it against scipy.signal.butter).  The
per-sample update has to run inside the compiled step loop (one sample per integrator step,
interleaved with the physics), where scipy's sosfilt cannot be called, so the transposed
direct-form II biquad is written here too.
"""

from __future__ import annotations

import numpy as np

from memsgyro_sim.jit import kernel


def butter_sos(order: int, corner_hz: float, rate_hz: float) -> np.ndarray:
    """Second-order sections (ceil(order / 2), 6) of a digital Butterworth low-pass.

    Analog poles s_k = W e^{j pi (2k + n + 1) / 2n}, k = 0 .. n-1, W = 2 f_s tan(pi f_c / f_s)
    (pre-warped), mapped by the bilinear transform z = (2 f_s + s) / (2 f_s - s), with the n
    zeros at z = -1 (Oppenheim & Schafer, Discrete-Time Signal Processing, 3rd ed., 7.2.2
    and appendix B).  One section per conjugate pair (the real pole of an odd order: a
    first-order one), each of unit gain at DC, the poles nearest the unit circle last.
    """
    if not 0 < corner_hz < rate_hz / 2:
        raise ValueError(f'filter corner {corner_hz} Hz must lie in (0, {rate_hz / 2:g}) Hz '
                         f'(half the integrator step rate)')
    w = np.tan(np.pi * corner_hz / rate_hz)          # W / (2 f_s)
    sections = []
    for k in range(order // 2):                      # the poles in the upper half-plane
        sw = w * np.exp(1j * np.pi * (2 * k + order + 1) / (2 * order))
        z = (1.0 + sw) / (1.0 - sw)
        a1, a2 = -2.0 * z.real, abs(z) ** 2
        g = (1.0 + a1 + a2) / 4.0
        sections.append((abs(z), [g, 2.0 * g, g, 1.0, a1, a2]))
    if order % 2:
        z = (1.0 - w) / (1.0 + w)                    # s = -W
        g = (1.0 - z) / 2.0
        sections.append((z, [g, g, 0.0, 1.0, -z, 0.0]))
    sections.sort(key=lambda section: section[0])
    return np.array([coefficients for _, coefficients in sections])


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
