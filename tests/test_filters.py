"""The electronics' Butterworth low-passes (sim/filters.py) against closed forms and scipy.

- The sections' response against the bilinear-transformed Butterworth magnitude
  |H(e^{jw})|^2 = 1 / (1 + (tan(w / 2) / tan(pi f_c / f_s))^(2n)) (Oppenheim & Schafer,
  Discrete-Time Signal Processing, 3rd ed., 7.2.2): exact up to round-off.
- The same sections as scipy.signal.butter(output='sos') designs (an independent design).
- The compiled per-sample update against scipy.signal.sosfilt.
- The equivalent noise bandwidth against a numerical integral of the analog |H|^2.
"""

import numpy as np
import pytest
import scipy.integrate
import scipy.signal

from memsgyro_sim.sim.filters import butter_sos, butterworth_enbw, sos_step

# Corner over step rate from 5e-4 (a 10 Hz sense filter at 20 kHz) to 0.45: the sections'
# a1, a2 lose ~(f_s / f_c)^2 eps near z = 1, so at these ratios the response holds to 1e-9.
CASES = [(n, fc) for n in range(1, 9) for fc in (10.0, 50.0, 1000.0, 9000.0)]
FS = 20000.0


def exact_gain(n, fc, f):
    ratio = np.tan(np.pi * f / FS) / np.tan(np.pi * fc / FS)
    return 1.0 / np.sqrt(1.0 + ratio ** (2 * n))


@pytest.mark.parametrize('n, fc', CASES)
def test_sections_give_the_bilinear_butterworth_response(n, fc):
    sos = butter_sos(n, fc, FS)
    assert sos.shape == ((n + 1) // 2, 6)
    f = np.geomspace(fc / 100.0, 0.49 * FS, 500)
    _, h = scipy.signal.sosfreqz(sos, f, fs=FS)
    assert np.max(np.abs(np.abs(h) - exact_gain(n, fc, f)) / exact_gain(n, fc, f)) < 1e-9
    _, h_scipy = scipy.signal.sosfreqz(scipy.signal.butter(n, fc, fs=FS, output='sos'), f,
                                       fs=FS)
    assert np.max(np.abs(h - h_scipy)) < 1e-9          # the phase too
    # Stable (every pole inside the unit circle), the nearest to it last.
    radii = [np.max(np.abs(np.roots(s[3:]))) for s in sos]
    assert max(radii) < 1.0 and radii == sorted(radii)


@pytest.mark.parametrize('n', [1, 2, 4, 7])
def test_compiled_update_matches_sosfilt(n):
    sos = butter_sos(n, 300.0, FS)
    x = np.random.default_rng(n).standard_normal(4000)
    z = np.zeros((sos.shape[0], 2))
    ours = np.array([sos_step(sos, z, v) for v in x])
    theirs = scipy.signal.sosfilt(sos, x)
    assert np.max(np.abs(ours - theirs)) < 1e-12 * np.max(np.abs(theirs))


@pytest.mark.parametrize('n', [1, 2, 4, 8])
def test_equivalent_noise_bandwidth(n):
    fc = 25.0
    integral, _ = scipy.integrate.quad(lambda f: 1.0 / (1.0 + (f / fc) ** (2 * n)), 0, np.inf)
    assert butterworth_enbw(n, fc) == pytest.approx(integral, rel=1e-9)


def test_corner_outside_the_band_is_refused():
    for fc in (0.0, -1.0, FS / 2):
        with pytest.raises(ValueError, match='must lie in'):
            butter_sos(4, fc, FS)
