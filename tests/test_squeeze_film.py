"""Tests for memsgyro_sim.model.squeeze_film against independent closed forms.

The code sums the Blech/Darling (translation) and Pan (tilt) DOUBLE sine series. The
main reference used here is an independently derived SINGLE series for the same
linearised Reynolds problem (sine series across W, exact cosh solution along L):

  translation, m odd:  k + i w c = (p W L / h) sum_m 8 kap^2 / (m^2 pi^2 b_m^2) [1 - T_m]
  tilt, m even:        k + i w c = (p W^3 L / h) sum_m 2 kap^2 / (m^2 pi^2 b_m^2) [1 - T_m]

with kap^2 = i sigma / W^2, b_m^2 = kap^2 + (m pi / W)^2, T_m = tanh(b_m L/2) / (b_m L/2).
It is obtained by writing the film pressure as P = -(z/h) u with
laplacian(u) - kap^2 u = -kap^2 (translation) or -kap^2 (x - W/2) (tilt), u = 0 on the edges.
At sigma -> 0 it reduces to the classic real closed forms (rectangular-duct / torsion-bar
type series):

  c_sq  = (mu L W^3 / h^3) [1 - (192 / pi^5)(W/L) sum_{m odd} tanh(m pi L / (2W)) / m^5]
  c_tlt = (mu L W^5 / (60 h^3)) [1 - (90 / pi^5)(W/L) sum_{k>=1} tanh(k pi L / W) / k^5]

and at sigma -> infinity to the gas-spring limits p A / h and p W^3 L / (12 h).
"""

import math
import time

import numpy as np
import pytest
from scipy.optimize import brentq

from closed_forms import film_single_series

from memsgyro_sim.model import squeeze_film as sf

# A representative air film: viscosity, 1 atm, 2 um gap, 100 um plate side.
MU = 1.8e-5
P_ATM = 101325.0
GAP = 2e-6
W = 100e-6


def omega_for_sigma(sigma, width=W, mu=MU, p=P_ATM, h=GAP):
    """Angular frequency giving squeeze number sigma = 12 mu w W^2 / (p h^2)."""
    return sigma * p * h * h / (12.0 * mu * width * width)


def single_series(sigma, width, length, tilt, mu=MU, p=P_ATM, h=GAP):
    """closed_forms.film_single_series for this module's air film: (k, c)."""
    return film_single_series(sigma, width, length, tilt, mu, p, h)


def tanh_sum_translation(aspect):
    """sum_{m odd} tanh(m pi L/(2W)) / m^5 for aspect = L/W."""
    m = 2.0 * np.arange(2000) + 1.0
    return float(np.sum(np.tanh(m * np.pi * aspect / 2.0) / m ** 5))


def tanh_sum_tilt(aspect):
    """sum_{k>=1} tanh(k pi L/W) / k^5 for aspect = L/W."""
    k = np.arange(1, 2001, dtype=float)
    return float(np.sum(np.tanh(k * np.pi * aspect) / k ** 5))


# ---------------------------------------------------------------- rarefaction, mean free path

def test_mean_free_path_scales_inversely_with_pressure():
    # lambda0 p0 / p is exact arithmetic; 10 mTorr = 1.33322 Pa gives ~5.2 mm (physics.md).
    assert sf.mean_free_path(0.068e-6, P_ATM, P_ATM) == pytest.approx(0.068e-6, rel=1e-15, abs=0)
    lam = sf.mean_free_path(0.068e-6, P_ATM, 10e-3 * P_ATM / 760.0)
    assert lam == pytest.approx(0.068e-6 * 760.0 / 10e-3, rel=1e-12, abs=0)
    assert round(lam * 1e3, 1) == 5.2


@pytest.mark.parametrize('gap_um, table', [(1, 5.2e-6), (5, 3.3e-5), (10, 7.4e-5), (20, 1.7e-4)])
def test_rarefaction_table_10_mtorr(gap_um, table):
    # physics.md table at 10 mTorr, lambda0 = 0.068 um at 1 atm; the table has 2 significant
    # digits, so the tolerance is half a unit in the second digit.
    lam = sf.mean_free_path(0.068e-6, P_ATM, 10e-3 * P_ATM / 760.0)
    ratio = sf.effective_viscosity(MU, lam, gap_um * 1e-6) / MU
    half_unit = 0.5 * 10.0 ** (math.floor(math.log10(table)) - 1)
    assert abs(ratio - table) <= half_unit


def test_rarefaction_continuum_limit():
    # Kn = 0 must give mu exactly; Kn = 1e-6 changes mu by 9.638e-6^1.159 ~ 1.1e-6 relative.
    assert sf.effective_viscosity(MU, 0.0, GAP) == MU
    assert sf.effective_viscosity(MU, 1e-6 * GAP, GAP) == pytest.approx(MU, rel=2e-6)
    assert sf.effective_viscosity(MU, 1.0, GAP, rarefaction=False) == MU


# ---------------------------------------------------------------- squeeze number, slide film

def test_squeeze_number_hand_value():
    # 12 * 1.8e-5 * 1e4 * (1e-4)^2 / (1e5 * (2e-6)^2) = 2.16e-8 / 4e-7 = 0.054 exactly.
    assert sf.squeeze_number(1.8e-5, 1e4, 1e-4, 1e5, 2e-6) == pytest.approx(0.054, rel=1e-12,
                                                                            abs=0)
    assert sf.squeeze_number(1.8e-5, 0.0, 1e-4, 1e5, 2e-6) == 0.0


def test_couette_viscosity_hand_values_and_limits():
    """Veijola & Turowski 2001, mu / (1 + 2 Kn + 0.2 Kn^0.788 exp(-Kn / 10)): by hand,
    Kn = 1 gives 1 / (3 + 0.2 e^-0.1) = 0.3143698 and Kn = 10 gives
    1 / (21 + 0.2 10^0.788 e^-1) = 0.0466166 of mu; Kn = 0, and rarefaction off, give mu."""
    assert sf.couette_viscosity(MU, GAP, GAP) / MU == pytest.approx(0.3143698, rel=1e-6, abs=0)
    assert sf.couette_viscosity(MU, 10 * GAP, GAP) / MU == pytest.approx(0.0466166, rel=1e-6,
                                                                         abs=0)
    assert sf.couette_viscosity(MU, 0.0, GAP) == MU
    assert sf.couette_viscosity(MU, 1.0, GAP, rarefaction=False) == MU


def test_couette_viscosity_reaches_the_free_molecular_shear():
    """At Kn = 1e4 a plate sliding at U over the substrate feels the free-molecular shear
    rho c_bar U / 4 = p sqrt(M / (2 pi R T)) U (kinetic theory, full accommodation), with
    no viscosity in it: air (M = 28.965 g/mol) at 300 K, the viscosity 1.846e-5 Pa s and
    mean free path 68 nm at 1 atm of the device defaults. Within 3 %: those two constants
    make mu / (rho c_bar lambda) = 0.493 where the limit mu / (2 Kn) takes 1/2 (1.5 %)."""
    mu, lam_atm, p_atm, T = 1.846e-5, 0.068e-6, 101325.0, 300.0
    p = 1e-3
    lam = lam_atm * p_atm / p
    h = lam / 1e4
    per_area = sf.slide_film_damping(sf.couette_viscosity(mu, lam, h), 1.0, h)
    free_molecular = p * math.sqrt(0.028965 / (2 * math.pi * 8.314462618 * T))
    assert per_area == pytest.approx(free_molecular, rel=0.03, abs=0)
    # The squeeze-film formula, used for shear before, was 13 times too low at midos_gyro's
    # Kn = 517 (1.333 Pa, 10 um): it is not a model of the Couette flow.
    squeeze = sf.effective_viscosity(mu, lam_atm * p_atm / 1.333, 1e-5)
    couette = sf.couette_viscosity(mu, lam_atm * p_atm / 1.333, 1e-5)
    assert couette / squeeze == pytest.approx(13.0, rel=0.01)


def test_slide_film_couette_hand_value():
    # 1.8e-5 Pa s * 1e-8 m^2 / 2e-6 m = 9e-8 N s/m; doubling the gap halves it.
    assert sf.slide_film_damping(1.8e-5, 1e-8, 2e-6) == pytest.approx(9e-8, rel=1e-12, abs=0)
    assert sf.slide_film_damping(1.8e-5, 1e-8, 4e-6) == pytest.approx(4.5e-8, rel=1e-12, abs=0)


# ---------------------------------------------------------------- low-sigma (incompressible)

def test_square_plate_low_sigma_classic_constant():
    # The classic 0.4217 is quoted to 4 digits: half a unit in the last place is 1.2e-4
    # relative, so 1.5e-4 covers rounding of the constant. The closed-form tanh series is
    # exact, so there only the series truncation (measured 1e-7) remains: 1e-5.
    k, c = sf.translation_coefficients(MU, P_ATM, W, W, GAP, 0.0)
    scale = MU * W * W ** 3 / GAP ** 3
    assert k == 0.0
    assert c / scale == pytest.approx(0.4217, rel=1.5e-4)
    exact = 1.0 - 192.0 / math.pi ** 5 * tanh_sum_translation(1.0)
    assert exact == pytest.approx(0.4217, rel=1.5e-4)  # the constant itself, independently
    assert c / scale == pytest.approx(exact, rel=1e-5)


def test_long_strip_low_sigma():
    # L/W = 100: the 1-D Reynolds result mu L W^3/h^3 is exceeded only by the end effect
    # 1 - (192/pi^5) zeta_odd(5) W/L = 1 - 0.6302 W/L, i.e. 0.63 %; so 1 % must hold against
    # the bare 1-D value, and 1e-5 against the value with the exact end correction.
    length = 100.0 * W
    k, c = sf.translation_coefficients(MU, P_ATM, W, length, GAP, 0.0)
    one_d = MU * length * W ** 3 / GAP ** 3
    assert c == pytest.approx(one_d, rel=1e-2)
    end_coeff = 192.0 / math.pi ** 5 * tanh_sum_translation(100.0)
    assert end_coeff == pytest.approx(0.6302, abs=1e-4)
    assert c == pytest.approx(one_d * (1.0 - end_coeff * W / length), rel=1e-5)
    assert c < one_d


def test_long_tilting_plate_low_sigma():
    # 1-D torsion result mu L W^5 / (60 h^3) with end effect (90/pi^5) zeta(5) W/L = 0.31 %
    # at L/W = 100: 0.5 % against the bare 1-D value, 1e-5 against the corrected one.
    length = 100.0 * W
    k, c = sf.tilt_coefficients(MU, P_ATM, W, length, GAP, 0.0)
    one_d = MU * length * W ** 5 / (60.0 * GAP ** 3)
    assert k == 0.0
    assert c == pytest.approx(one_d, rel=5e-3, abs=0)
    corrected = one_d * (1.0 - 90.0 / math.pi ** 5 * (W / length) * tanh_sum_tilt(100.0))
    assert c == pytest.approx(corrected, rel=1e-5, abs=0)


def test_square_tilting_plate_low_sigma():
    # 0.01160 quoted to 4 significant digits: half a unit is 4.3e-4 relative -> 5e-4.
    k, c = sf.tilt_coefficients(MU, P_ATM, W, W, GAP, 0.0)
    scale = MU * W * W ** 5 / GAP ** 3
    assert c / scale == pytest.approx(0.01160, rel=5e-4)
    exact = (1.0 - 90.0 / math.pi ** 5 * tanh_sum_tilt(1.0)) / 60.0
    assert exact == pytest.approx(0.01160, rel=5e-4)
    assert c / scale == pytest.approx(exact, rel=1e-5)


# ---------------------------------------------------------------- all sigma vs single series

@pytest.mark.parametrize('tilt', [False, True])
@pytest.mark.parametrize('aspect', [1.0, 0.5, 2.0, 10.0, 100.0])
@pytest.mark.parametrize('sigma', [0.0, 1.0, 21.6, 100.0, 1000.0])
def test_double_series_matches_single_series(tilt, aspect, sigma):
    # Spec accuracy is 1e-4 relative up to sigma = 1000; the reference single series is
    # converged to < 1e-9 (its terms fall like 1/m^4). Measured worst case 7.5e-5 (c, 100:1
    # strip, sigma = 1000). k is compared absolutely at sigma = 0 (it must be exactly 0).
    length = aspect * W
    omega = omega_for_sigma(sigma)
    fun = sf.tilt_coefficients if tilt else sf.translation_coefficients
    k, c = fun(MU, P_ATM, W, length, GAP, omega)
    k_ref, c_ref = single_series(sigma, W, length, tilt)
    assert c == pytest.approx(c_ref, rel=1e-4, abs=0)
    if sigma == 0.0:
        assert k == 0.0
    else:
        assert k == pytest.approx(k_ref, rel=1e-4, abs=0)


@pytest.mark.parametrize('tilt', [False, True])
@pytest.mark.parametrize('aspect', [1.0, 0.25, 4.0, 100.0])
@pytest.mark.parametrize('sigma', [0.0, 1.0, 21.6, 100.0, 1000.0])
def test_default_terms_converged_by_doubling(tilt, aspect, sigma):
    # Doubling the number of terms must change k and c by < 1e-4 relative (the spec).
    length = aspect * W
    omega = omega_for_sigma(sigma)
    fun = sf.tilt_coefficients if tilt else sf.translation_coefficients
    k1, c1 = fun(MU, P_ATM, W, length, GAP, omega)
    k2, c2 = fun(MU, P_ATM, W, length, GAP, omega, terms=2 * sf.DEFAULT_TERMS)
    assert c1 == pytest.approx(c2, rel=1e-4, abs=0)
    assert k1 == pytest.approx(k2, rel=1e-4, abs=0.0)


@pytest.mark.parametrize('sigma', [0.0, 5.0, 100.0, 1000.0])
def test_translation_symmetric_in_width_and_length(sigma):
    # The vented rectangle is the same plate whichever side is called W, so the coefficients
    # at a given omega must not depend on the labelling (sigma is rescaled internally).
    length = 3.0 * W
    omega = omega_for_sigma(sigma)
    a = sf.translation_coefficients(MU, P_ATM, W, length, GAP, omega)
    b = sf.translation_coefficients(MU, P_ATM, length, W, GAP, omega)
    assert a[1] == pytest.approx(b[1], rel=1e-4)
    assert a[0] == pytest.approx(b[0], rel=1e-4, abs=0.0)


# ---------------------------------------------------------------- crossover and high sigma

def test_square_plate_spring_damping_crossover():
    # physics.md: k_sq = omega c_sq at sigma_c = 21.6 for a square plate (+-0.1). The same root
    # of the independent single series must agree to 1e-4 (both converged far below that).
    def excess(sigma, ref=False):
        omega = omega_for_sigma(sigma)
        if ref:
            k, c = single_series(sigma, W, W, tilt=False)
        else:
            k, c = sf.translation_coefficients(MU, P_ATM, W, W, GAP, omega)
        return k - omega * c

    sigma_c = brentq(excess, 5.0, 100.0, xtol=1e-9)
    assert sigma_c == pytest.approx(21.6, abs=0.1)
    assert sigma_c == pytest.approx(brentq(excess, 5.0, 100.0, args=(True,), xtol=1e-9),
                                    rel=1e-4)
    # The one-term estimate pi^2 (1 + c^2) = 19.7 is below the full value.
    assert 2.0 * math.pi ** 2 < sigma_c


@pytest.mark.parametrize('tilt', [False, True])
@pytest.mark.parametrize('aspect', [1.0, 2.0, 0.5])
def test_high_sigma_gas_spring_limit(tilt, aspect):
    # Sealed-film (Boyle, isothermal) limits: k -> p A / h (translation) and
    # p W^3 L / (12 h) = integral of p (x - W/2)^2 / h (tilt). The vented edges make the approach
    # slow. Edge-layer asymptotics (exact 1-D edge solution e^(-kap x), kap W = sqrt(i sigma);
    # the O(1/sigma) corrections are purely imaginary, i.e. damping-like):
    #   translation: k / (pA/h)         = 1 - sqrt(2) (1 + W/L) / sqrt(sigma) + O(sigma^-1.5)
    #   tilt:        k / (pW^3L/(12h))  = 1 - sqrt(2) (3 + W/L) / sqrt(sigma) + O(sigma^-1.5)
    # (tilt edges at x = 0, W carry 3x the mean lever arm squared). Tolerance 1/sigma: the
    # remainder must be below the O(1/sigma) scale. 800 terms keep truncation < 1e-6 here.
    length = aspect * W
    if tilt:
        fun, spring, edge = sf.tilt_coefficients, P_ATM * W ** 3 * length / (12.0 * GAP), 3.0
    else:
        fun, spring, edge = sf.translation_coefficients, P_ATM * W * length / GAP, 1.0
    edge = math.sqrt(2.0) * (edge + W / length)
    for sigma in (1e4, 1e5):
        k, c = fun(MU, P_ATM, W, length, GAP, omega_for_sigma(sigma), terms=800)
        assert k / spring == pytest.approx(1.0 - edge / math.sqrt(sigma), abs=1.0 / sigma)


def test_high_sigma_square_plate_not_within_2_percent_at_1e4():
    # The brief asked for k_sq within 2 % of pA/h at sigma = 1e4: with the vented-edge series
    # (as in physics.md) the square plate is 2 sqrt(2)/100 = 2.83 % short there; 2 % is reached
    # only for sigma > (2 sqrt(2)/0.02)^2 = 2e4. Default terms are enough for k at 1e4.
    spring = P_ATM * W * W / GAP
    k, _ = sf.translation_coefficients(MU, P_ATM, W, W, GAP, omega_for_sigma(1e4))
    assert 1.0 - k / spring == pytest.approx(2.0 * math.sqrt(2.0) / 100.0, abs=1e-5)
    assert 1.0 - k / spring > 0.02
    k, _ = sf.translation_coefficients(MU, P_ATM, W, W, GAP, omega_for_sigma(2.1e4), terms=200)
    assert 1.0 - k / spring < 0.02


# ---------------------------------------------------------------- omega = 0

@pytest.mark.parametrize('fun', [sf.translation_coefficients, sf.tilt_coefficients])
def test_zero_omega_exact_incompressible_limit(fun):
    # omega = 0: k must be exactly 0 (no 0/0) and c finite, positive and continuous with
    # tiny omega (sigma ~ 1e-9, where the relative change in c is O(sigma^2) ~ 1e-18).
    k0, c0 = fun(MU, P_ATM, W, 2 * W, GAP, 0.0)
    k1, c1 = fun(MU, P_ATM, W, 2 * W, GAP, omega_for_sigma(1e-9))
    assert k0 == 0.0
    assert math.isfinite(c0) and c0 > 0.0
    assert c1 == pytest.approx(c0, rel=1e-12, abs=0)
    # k / (omega c) ~ sigma / pi^2 ~ 1e-10 at sigma = 1e-9.
    assert 0.0 < k1 < 1e-8 * omega_for_sigma(1e-9) * c1


# ---------------------------------------------------------------- input validation

PLATE_ARGS = ['viscosity_eff', 'pressure', 'width', 'length', 'gap', 'omega']


@pytest.mark.parametrize('fun', [sf.translation_coefficients, sf.tilt_coefficients])
@pytest.mark.parametrize('name', PLATE_ARGS)
@pytest.mark.parametrize('bad', [0.0, -1.0, float('nan'), float('inf')])
def test_plate_validation(fun, name, bad):
    args = dict(viscosity_eff=MU, pressure=P_ATM, width=W, length=W, gap=GAP, omega=1e4)
    if name == 'omega' and bad == 0.0:
        return  # omega = 0 is allowed (incompressible limit)
    args[name] = bad
    allowed = r'\[0, inf\)' if name == 'omega' else r'\(0, inf\)'
    with pytest.raises(ValueError, match=rf'^{name} must be .*allowed range {allowed}'):
        fun(**args)


@pytest.mark.parametrize('fun', [sf.translation_coefficients, sf.tilt_coefficients])
@pytest.mark.parametrize('bad', [0, -3, 2.5, True])
def test_terms_validation(fun, bad):
    with pytest.raises(ValueError, match=r'^terms must be an integer >= 1'):
        fun(MU, P_ATM, W, W, GAP, 1e4, terms=bad)


@pytest.mark.parametrize('call, name, allowed', [
    (lambda: sf.mean_free_path(0.0, P_ATM, 1.0), 'mean_free_path_ref', r'\(0, inf\)'),
    (lambda: sf.mean_free_path(1e-7, -1.0, 1.0), 'pressure_ref', r'\(0, inf\)'),
    (lambda: sf.mean_free_path(1e-7, P_ATM, 0.0), 'pressure', r'\(0, inf\)'),
    (lambda: sf.effective_viscosity(0.0, 1e-7, GAP), 'viscosity', r'\(0, inf\)'),
    (lambda: sf.effective_viscosity(MU, -1e-7, GAP), 'mean_free_path', r'\[0, inf\)'),
    (lambda: sf.effective_viscosity(MU, 1e-7, 0.0), 'gap', r'\(0, inf\)'),
    (lambda: sf.squeeze_number(-MU, 1.0, W, P_ATM, GAP), 'viscosity_eff', r'\(0, inf\)'),
    (lambda: sf.squeeze_number(MU, -1.0, W, P_ATM, GAP), 'omega', r'\[0, inf\)'),
    (lambda: sf.squeeze_number(MU, 1.0, 0.0, P_ATM, GAP), 'width', r'\(0, inf\)'),
    (lambda: sf.squeeze_number(MU, 1.0, W, 0.0, GAP), 'pressure', r'\(0, inf\)'),
    (lambda: sf.squeeze_number(MU, 1.0, W, P_ATM, -GAP), 'gap', r'\(0, inf\)'),
    (lambda: sf.slide_film_damping(0.0, 1e-8, GAP), 'viscosity_eff', r'\(0, inf\)'),
    (lambda: sf.slide_film_damping(MU, -1e-8, GAP), 'area', r'\(0, inf\)'),
    (lambda: sf.slide_film_damping(MU, 1e-8, 0.0), 'gap', r'\(0, inf\)'),
])
def test_scalar_function_validation(call, name, allowed):
    with pytest.raises(ValueError, match=rf'^{name} must be .*allowed range {allowed}'):
        call()


# ---------------------------------------------------------------- performance

@pytest.mark.parametrize('fun', [sf.translation_coefficients, sf.tilt_coefficients])
@pytest.mark.parametrize('aspect', [1.0, 100.0])
def test_call_is_quick(fun, aspect):
    # Budget 5 ms per call; best of 10 calls so that a busy machine does not fail the test.
    best = math.inf
    for _ in range(10):
        t0 = time.perf_counter()
        fun(MU, P_ATM, W, aspect * W, GAP, omega_for_sigma(100.0))
        best = min(best, time.perf_counter() - t0)
    assert best < 5e-3
