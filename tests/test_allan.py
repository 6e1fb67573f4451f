"""Tests of the Allan-deviation noise statistics against synthetic noise of known amplitude.

Every record is generated here, independently of the code under test, with a
fixed seed, and every "truth" is the generator's parameter:

* white rate noise of ONE-SIDED density n [rad/s/sqrt(Hz)]: samples with std
  n sqrt(fs/2); IEEE 952 (two-sided) ARW N = n/sqrt(2);
* rate random walk K [rad/s/sqrt(s)]: cumulative sum of white increments with
  std K sqrt(dt);
* flicker rate noise of bias instability B [rad/s]: Kasdin & Walter (1992)
  fractional-integration filter h_k = h_{k-1} (k - 1/2)/k applied to white
  noise of variance Q = B^2.  Its one-sided PSD is Q/(pi f) (Kasdin 1995,
  S(f) = 2 Q tau0 / |2 sin(pi f tau0)|^alpha, alpha = 1, f << fs), so
  h_-1 = B^2/pi, i.e. the IEEE 952 two-sided level (B^2/2pi)/f, whose Allan
  deviation is 0.664 B.

The Allan deviation used for the independent checks is a plain numpy
overlapping estimator (NIST SP 1065 eq. 11) written here, and its 68.3 % CI
uses Stein's white-FM EDF (SP 1065 table 5), not the Greenhall EDF of the code.
"""

import json
import math

import numpy as np
import pytest
import scipy.stats
import yaml

from memsgyro_sim.analysis import allan as A
from memsgyro_sim.analysis.allan_plot import plot_allan
from memsgyro_sim.analysis.kalibr import ACCEL_PLACEHOLDER, kalibr_imu_yaml

DEG = math.pi / 180.0
ONE_SIGMA = 0.6826894921370859


# --------------------------------------------------------------------------- generators

def white_rate(rng, n_samples, fs, density_one_sided):
    """White rate noise of one-sided ASD n: per-sample std n sqrt(fs/2)."""
    return rng.standard_normal(n_samples) * density_one_sided * math.sqrt(fs / 2.0)


def rate_random_walk(rng, n_samples, fs, k):
    """Rate random walk K: cumsum of increments with std K sqrt(dt)."""
    return np.cumsum(rng.standard_normal(n_samples) * k * math.sqrt(1.0 / fs))


def flicker_rate(rng, n_samples, b):
    """Flicker rate noise with sigma_flat = 0.664 B (Kasdin-Walter, Q = B^2, see module doc)."""
    k = np.arange(1, n_samples)
    h = np.ones(n_samples)
    h[1:] = np.cumprod((k - 0.5) / k)
    w = rng.standard_normal(n_samples) * b
    n_fft = 1 << int(math.ceil(math.log2(2 * n_samples)))
    return np.fft.irfft(np.fft.rfft(w, n_fft) * np.fft.rfft(h, n_fft), n_fft)[:n_samples]


def oadev_numpy(rate, fs, m):
    """Independent overlapping ADEV at tau = m/fs (SP 1065 eq. 11) from the integrated rate."""
    x = np.concatenate([[0.0], np.cumsum(rate) / fs])
    d = x[2 * m:] - 2.0 * x[m:-m] + x[:-2 * m]
    return math.sqrt(np.mean(d * d) / 2.0) / (m / fs)


def stein_white_ci_halfwidth(n_samples, m):
    """Relative half width of the 68.3 % CI of sigma for white FM (Stein EDF, SP 1065 tab. 5)."""
    n = n_samples + 1
    edf = (3.0 * (n - 1) / (2.0 * m) - 2.0 * (n - 2) / n) * 4.0 * m * m / (4.0 * m * m + 5.0)
    lo = math.sqrt(edf / scipy.stats.chi2.ppf(0.5 + ONE_SIGMA / 2, edf))
    hi = math.sqrt(edf / scipy.stats.chi2.ppf(0.5 - ONE_SIGMA / 2, edf))
    return 0.5 * (hi - lo)


# --------------------------------------------------------------------------- fixtures

FS_W, T_W, N1S = 100.0, 3600.0, 1.0e-3          # white: one-sided 1e-3 rad/s/sqrt(Hz)
FS_K, T_K, K_TRUE = 50.0, 3600.0, 1.0e-4        # RRW: K = 1e-4 rad/s/sqrt(s)
FS_F, T_F, B_TRUE = 50.0, 3600.0, 5.0e-5        # flicker: B = 5e-5 rad/s
FS_C, T_C, N_C, K_C = 20.0, 4 * 3600.0, 2.0e-4, 2.0e-5   # white + RRW


@pytest.fixture(scope='module')
def white():
    rate = white_rate(np.random.default_rng(1), int(FS_W * T_W), FS_W, N1S)
    res = A.overlapping_adev(rate, FS_W)
    return rate, res, A.fit_noise_terms(res)


@pytest.fixture(scope='module')
def combined():
    rng = np.random.default_rng(4)
    n = int(FS_C * T_C)
    rate = (white_rate(rng, n, FS_C, math.sqrt(2.0) * N_C)
            + rate_random_walk(rng, n, FS_C, K_C))
    res = A.overlapping_adev(rate, FS_C)
    return rate, res, A.fit_noise_terms(res)


@pytest.fixture(scope='module')
def flicker():
    rate = flicker_rate(np.random.default_rng(3), int(FS_F * T_F), B_TRUE)
    res = A.overlapping_adev(rate, FS_F)
    return rate, res, A.fit_noise_terms(res)


# --------------------------------------------------------------------------- ADEV itself

def test_oadev_matches_independent_estimator_and_ci_brackets(white):
    rate, res, _ = white
    for m in (1, 10, 100, 1000, 10000):
        i = int(np.argmin(np.abs(res.taus_s - m / FS_W)))
        assert res.taus_s[i] == pytest.approx(m / FS_W)
        assert res.adev_rad_s[i] == pytest.approx(oadev_numpy(rate, FS_W, m), rel=1e-9, abs=0)
    assert np.all(res.adev_low_rad_s < res.adev_rad_s)
    assert np.all(res.adev_rad_s < res.adev_high_rad_s)
    # default grid: ~10 per decade, up to N/10 samples
    assert res.taus_s[0] == pytest.approx(1.0 / FS_W)
    assert res.taus_s[-1] <= 0.1 * T_W + 1e-9
    assert 9 <= np.sum((res.taus_s >= 1.0) & (res.taus_s < 10.0)) <= 11
    # white noise: identified as alpha = 0 and the CI close to Stein's white-FM CI
    i1 = int(np.argmin(np.abs(res.taus_s - 1.0)))
    assert res.noise_alpha[i1] == 0
    rel_half = 0.5 * (res.adev_high_rad_s[i1] - res.adev_low_rad_s[i1]) / res.adev_rad_s[i1]
    assert rel_half == pytest.approx(stein_white_ci_halfwidth(rate.size, int(FS_W)), rel=0.2)


def test_input_validation():
    with pytest.raises(ValueError):
        A.overlapping_adev(np.zeros(10), 100.0)
    with pytest.raises(ValueError):
        A.overlapping_adev(np.full(1000, np.nan), 100.0)
    with pytest.raises(ValueError):
        A.overlapping_adev(np.zeros((100, 3)), 100.0)
    with pytest.raises(ValueError):
        A.overlapping_adev(np.zeros(1000), 0.0)


# --------------------------------------------------------------------------- white noise

def test_white_noise_arw(white):
    rate, _, terms = white
    n_true = N1S / math.sqrt(2.0)                  # IEEE 952 two-sided
    half = stein_white_ci_halfwidth(rate.size, int(FS_W))   # ~1.2 % for 1 h at tau = 1 s
    err = abs(terms.arw_rad_s_rthz / n_true - 1.0)
    assert err <= half, (terms.arw_rad_s_rthz, n_true, half)
    assert err <= 0.05
    assert terms.arw_low_rad_s_rthz <= n_true <= terms.arw_high_rad_s_rthz
    # the one-sided density comes back as n, and the ARW is NOT n (convention matters)
    assert terms.rate_noise_density_rad_s_rthz == pytest.approx(N1S, rel=half)
    assert abs(terms.arw_rad_s_rthz / N1S - 1.0) > 0.25
    # deg/sqrt(h) by hand: rad/sqrt(s) * 180/pi * sqrt(3600)
    assert terms.arw_deg_rth == pytest.approx(terms.arw_rad_s_rthz * 180.0 / math.pi * 60.0)
    # independent reading: sigma(1 s) of the numpy estimator times sqrt(1 s)
    assert terms.arw_rad_s_rthz == pytest.approx(oadev_numpy(rate, FS_W, int(FS_W)), rel=half)


def test_white_noise_json_keys_and_units(white):
    _, res, terms = white
    d = terms.to_dict()
    text = json.dumps(d)                            # serialisable as is
    back = json.loads(text)
    for key in ('arw_rad_s_rthz', 'arw_deg_rth', 'rate_noise_density_rad_s_rthz',
                'bias_instability_rad_s', 'bias_instability_deg_h', 'bias_instability_tau_s',
                'rate_random_walk_rad_s2_rthz', 'bias_instability_reason',
                'rate_random_walk_reason', 'bias_instability_upper_bound_rad_s',
                'rate_random_walk_upper_bound_rad_s2_rthz', 'convention', 'ci_level'):
        assert key in back, key
    assert back['arw_rad_s_rthz'] == terms.arw_rad_s_rthz
    assert 'two-sided' in back['convention']
    r = json.loads(json.dumps(res.to_dict()))
    for key in ('taus_s', 'adev_rad_s', 'adev_low_rad_s', 'adev_high_rad_s', 'adev_deg_h',
                'edf', 'sample_rate_hz', 'n_samples', 'ci_level'):
        assert key in r, key
    assert r['adev_deg_h'][0] == pytest.approx(r['adev_rad_s'][0] * 180 / math.pi * 3600)
    # numeric keys all carry a unit suffix (or are dimensionless by name)
    unitless = {'ci_level'}
    for key, val in back.items():
        if isinstance(val, float) and key not in unitless:
            assert key.endswith(('_rad_s', '_rthz', '_rth', '_deg_h', '_s')), key


def test_pure_white_gives_no_bias_instability_or_rrw(white):
    _, res, terms = white
    assert terms.bias_instability_rad_s is None
    assert terms.bias_instability_deg_h is None and terms.bias_instability_tau_s is None
    assert terms.bias_instability_reason
    assert terms.rate_random_walk_rad_s2_rthz is None
    assert terms.rate_random_walk_reason
    # only a bound, and it is the one the data support: min upper CI limit / 0.664
    assert terms.bias_instability_upper_bound_rad_s == pytest.approx(
        np.min(res.adev_high_rad_s) / A.FLICKER_FACTOR)
    assert terms.rate_random_walk_upper_bound_rad_s2_rthz == pytest.approx(
        np.min(res.adev_high_rad_s * np.sqrt(3.0 / res.taus_s)))
    assert json.loads(json.dumps(terms.to_dict()))['bias_instability_rad_s'] is None
    assert 'not identified' in terms.summary()


# --------------------------------------------------------------------------- RRW

def test_rate_random_walk():
    """K within 20 %: at the longest taus a RRW record has only EDF ~ 10 per point
    (+-22 % on sigma), the +1/2 line averages strongly correlated points; over
    100 seeds of this 1 h record the fitted K scattered by 1 % (std), and the
    reported 68 % CI (read at the middle of the +1/2 region) contained the truth in 90 %
    of seeds 2000..2099."""
    rate = rate_random_walk(np.random.default_rng(2), int(FS_K * T_K), FS_K, K_TRUE)
    terms = A.fit_noise_terms(A.overlapping_adev(rate, FS_K))
    k = terms.rate_random_walk_rad_s2_rthz
    assert k is not None, terms.rate_random_walk_reason
    assert abs(k / K_TRUE - 1.0) <= 0.20
    assert (terms.rate_random_walk_low_rad_s2_rthz <= K_TRUE
            <= terms.rate_random_walk_high_rad_s2_rthz)
    # sigma(3 s) of the independent estimator is K (IEEE 952: sigma = K sqrt(tau/3))
    assert oadev_numpy(rate, FS_K, int(3 * FS_K)) == pytest.approx(K_TRUE, rel=0.05)
    assert terms.rate_random_walk_deg_h_rth == pytest.approx(k * 180 / math.pi * 3600 * 60)
    assert terms.arw_rad_s_rthz is None and terms.bias_instability_rad_s is None


# --------------------------------------------------------------------------- flicker

def test_flicker_bias_instability(flicker):
    """B within 25 %: the minimum of a noisy flat curve is biased low; over 100
    seeds of this record B/B_true was 0.91 +- 0.07 (min 0.74)."""
    rate, _, terms = flicker
    # the generator really has the theoretical flat level (independent estimator, 10 s)
    assert oadev_numpy(rate, FS_F, int(10 * FS_F)) == pytest.approx(0.6643 * B_TRUE, rel=0.1)
    b = terms.bias_instability_rad_s
    assert b is not None, terms.bias_instability_reason
    assert abs(b / B_TRUE - 1.0) <= 0.25
    assert terms.bias_instability_sigma_min_rad_s == pytest.approx(0.664 * b, rel=1e-3)
    assert terms.bias_instability_deg_h == pytest.approx(b * 180 / math.pi * 3600)
    assert terms.bias_instability_tau_s > 1.0
    assert terms.arw_rad_s_rthz is None and terms.rate_random_walk_rad_s2_rthz is None


# --------------------------------------------------------------------------- combined

def test_white_plus_rrw_both_recovered_and_crossover_not_called_bias_instability(combined):
    rate, _, terms = combined
    half = stein_white_ci_halfwidth(rate.size, int(FS_C))
    assert abs(terms.arw_rad_s_rthz / N_C - 1.0) <= half  # within the 68 % CI (~0.6 %)
    assert abs(terms.rate_random_walk_rad_s2_rthz / K_C - 1.0) <= 0.20
    # the V-shaped minimum at tau = sqrt(3) N/K ~ 17 s is a crossover, not a flicker floor
    assert terms.bias_instability_rad_s is None
    assert 'consistent' in terms.bias_instability_reason or 'no flat' in \
        terms.bias_instability_reason
    assert terms.arw_fit_tau_max_s < 17.3 < terms.rrw_fit_tau_min_s


def test_short_white_plus_rrw_records_never_get_a_bias_instability():
    """20-min records (N = 2e-4, K = 2e-5, crossover ~17 s, T/10 = 120 s): the
    power-law fit sometimes sees a flat region at the crossover; the nested-model
    test must reject it.  With that test disabled, 7 of seeds 0..199 (3 and 7
    among them) came back with a spurious B; with it, none."""
    fs, n = 50.0, int(50.0 * 1200)
    for seed in range(20):
        rng = np.random.default_rng(seed)
        rate = white_rate(rng, n, fs, math.sqrt(2.0) * 2e-4) + rate_random_walk(rng, n, fs, 2e-5)
        terms = A.fit_noise_terms(A.overlapping_adev(rate, fs))
        assert terms.bias_instability_rad_s is None, (seed, terms.summary())
        assert terms.bias_instability_upper_bound_rad_s > 0


# --------------------------------------------------------------------------- Kalibr

def test_kalibr_yaml_gyro_terms(combined):
    rate, _, terms = combined
    text = kalibr_imu_yaml(terms, FS_C, '/gyro/imu')
    d = yaml.safe_load(text)
    assert set(d) == {'accelerometer_noise_density', 'accelerometer_random_walk',
                      'gyroscope_noise_density', 'gyroscope_random_walk', 'rostopic',
                      'update_rate'}
    # independent: Allan deviation at tau = 1 s from the numpy estimator (two-sided N)
    sigma_1s = oadev_numpy(rate, FS_C, int(FS_C))
    half = stein_white_ci_halfwidth(rate.size, int(FS_C))
    # sigma(1 s) also has a ~0.5 % RRW share here: allow CI + that share
    k_share = math.sqrt(1.0 + (K_C ** 2 / 3.0) / N_C ** 2) - 1.0
    assert d['gyroscope_noise_density'] == pytest.approx(sigma_1s, rel=half + k_share)
    assert d['gyroscope_noise_density'] == pytest.approx(terms.arw_rad_s_rthz, rel=1e-8)
    assert d['gyroscope_random_walk'] == pytest.approx(terms.rate_random_walk_rad_s2_rthz,
                                                       rel=1e-8, abs=0)
    assert d['update_rate'] == FS_C
    assert d['rostopic'] == '/gyro/imu'
    assert d['accelerometer_noise_density'] == ACCEL_PLACEHOLDER['accelerometer_noise_density']
    assert 'NOT MEASURED' in text


def test_kalibr_discrete_sigma_is_sample_std(white):
    """Kalibr: sigma_gd = sigma_g / sqrt(dt) must equal the per-sample std of white noise."""
    rate, _, terms = white
    d = yaml.safe_load(kalibr_imu_yaml(terms, FS_W, '/imu'))
    sigma_gd = d['gyroscope_noise_density'] * math.sqrt(d['update_rate'])
    assert sigma_gd == pytest.approx(np.std(rate), rel=0.02)
    # RRW not identified: the bound is written and said so
    text = kalibr_imu_yaml(terms, FS_W, '/imu')
    assert 'UPPER BOUND' in text
    assert d['gyroscope_random_walk'] == pytest.approx(
        terms.rate_random_walk_upper_bound_rad_s2_rthz, rel=1e-8, abs=0)


def test_kalibr_accel_and_errors(white, flicker):
    _, _, terms = white
    acc = {'accelerometer_noise_density': 1.5e-3, 'accelerometer_random_walk': 3e-5}
    text = kalibr_imu_yaml(terms, 200.0, '/imu0', accel=acc)
    d = yaml.safe_load(text)
    assert d['accelerometer_noise_density'] == 1.5e-3
    assert d['accelerometer_random_walk'] == 3e-5      # PyYAML would load '3e-05' as a str
    assert all(isinstance(d[k], float) for k in d if k != 'rostopic')
    assert 'NOT MEASURED' not in text
    with pytest.raises(ValueError):
        kalibr_imu_yaml(terms, 0.0, '/imu0')
    with pytest.raises(ValueError):
        kalibr_imu_yaml(flicker[2], 50.0, '/imu0')      # no ARW identified


# --------------------------------------------------------------------------- plot

def test_plot_png_and_annotations_match_numbers(tmp_path):
    """White + flicker + RRW record so that all three read-off points are drawn."""
    fs, n = 10.0, int(10.0 * 6 * 3600)
    rng = np.random.default_rng(5)
    rate = (white_rate(rng, n, fs, math.sqrt(2.0) * 1e-4) + flicker_rate(rng, n, 6.7e-5)
            + rate_random_walk(rng, n, fs, 5.5e-6))
    res = A.overlapping_adev(rate, fs)
    terms = A.fit_noise_terms(res)
    d = terms.to_dict()
    assert d['arw_rad_s_rthz'] and d['bias_instability_rad_s'] and \
        d['rate_random_walk_rad_s2_rthz'], terms.summary()
    path = tmp_path / 'allan.png'
    info = plot_allan(res, terms, str(path))
    blob = path.read_bytes()
    assert blob[:8] == b'\x89PNG\r\n\x1a\n'
    assert len(blob) > 10_000
    texts = '\n'.join(info.figure_texts)
    for key in ('arw_rad_s_rthz', 'arw_deg_rth', 'bias_instability_rad_s',
                'bias_instability_deg_h', 'bias_instability_tau_s',
                'rate_random_walk_rad_s2_rthz', 'rate_random_walk_deg_h_rth'):
        assert ('%.4g' % d[key]) in texts, (key, texts)
    to_deg_h = 180.0 / math.pi * 3600.0
    expected = [(1.0, d['arw_rad_s_rthz'] * to_deg_h),
                (3.0, d['rate_random_walk_rad_s2_rthz'] * to_deg_h),
                (d['bias_instability_tau_s'], d['bias_instability_sigma_min_rad_s'] * to_deg_h)]
    for x, y in expected:
        assert any(abs(mx - x) < 1e-9 * x and abs(my / y - 1) < 1e-9
                   for mx, my in info.figure_markers), (x, y, info.figure_markers)
    # the B marker sits on the measured curve at tau_B
    i = int(np.argmin(np.abs(res.taus_s - d['bias_instability_tau_s'])))
    assert res.adev_rad_s[i] == pytest.approx(d['bias_instability_sigma_min_rad_s'])


def test_plot_not_identified_terms_are_stated(white, tmp_path):
    _, res, terms = white
    info = plot_allan(res, terms, str(tmp_path / 'w.png'))
    note = info.annotations['not_identified']
    assert 'B not identified' in note and 'K not identified' in note
    assert ('%.4g' % terms.bias_instability_upper_bound_rad_s) in note



def test_plot_of_a_record_too_short_for_any_bound_says_so(tmp_path):
    """Too few taus for a slope line: no term and no bound; the box said '<= n/a'."""
    rate = np.random.default_rng(3).standard_normal(400)
    res = A.overlapping_adev(rate, FS_W)
    terms = A.fit_noise_terms(res, max_tau_s=res.taus_s[1])       # two taus: no line
    assert terms.arw_upper_bound_rad_s_rthz is None
    note = plot_allan(res, terms, str(tmp_path / 's.png')).annotations['not_identified']
    assert 'n/a' not in note and note.count('(no bound: too few points)') == 3


# --------------------------------------------------------------------------- units

def test_unit_conversions_by_hand():
    # 1 deg/sqrt(h) = pi/180 rad / sqrt(3600 s) = pi/180/60 rad/sqrt(s)
    assert A.arw_deg_rth_to_rad_rts(1.0) == pytest.approx(math.pi / 180.0 / 60.0, rel=1e-15, abs=0)
    assert A.arw_rad_rts_to_deg_rth(math.pi / 180.0 / 60.0) == pytest.approx(1.0, rel=1e-15, abs=0)
    # 1 deg/h = pi/180/3600 rad/s = 4.8481e-6 rad/s
    assert A.rad_s_to_deg_h(math.pi / 180.0 / 3600.0) == pytest.approx(1.0, rel=1e-15, abs=0)
    assert A.rad_s_to_deg_h(4.8481368e-6) == pytest.approx(1.0, rel=1e-7)
    # 1 deg/h/sqrt(h) = pi/180/3600/60 rad/s/sqrt(s)
    assert A.rrw_rad_s2_rthz_to_deg_h_rth(math.pi / 180 / 3600 / 60) == pytest.approx(1.0)
    assert A.two_sided_to_one_sided_density(1.0) == pytest.approx(math.sqrt(2.0))
    assert A.one_sided_to_two_sided_density(math.sqrt(2.0)) == pytest.approx(1.0)
    assert A.FLICKER_FACTOR == pytest.approx(0.6643, abs=1e-4)
    # MDR = n sqrt(BW) with the one-sided density: 1e-3 rad/s/sqrt(Hz) over 100 Hz = 1e-2 rad/s
    assert A.mdr(1e-3, 100.0) == pytest.approx(1e-2)
    assert A.mdr(0.01 * DEG, 25.0) == pytest.approx(0.05 * DEG)
    with pytest.raises(ValueError):
        A.mdr(1e-3, 0.0)
    with pytest.raises(ValueError):
        A.mdr(-1e-3, 10.0)
