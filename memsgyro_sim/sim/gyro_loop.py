"""The compiled gyro loop: physics steps interleaved with the drive and sense electronics.

Per integrator step h: the drive voltage at the step's Runge-Kutta stage times comes from
the numerically controlled oscillator (phase phi, frequency w; V_dc + polarity V_ac sin phi,
the polarity that makes the drive's force at resonance lead its motion), the frame rate
from the critically damped command filter, and one Lawson step of the full equations
(`integrator.lawson_step`, the single source of the dynamics) advances the body, plus the
Brownian state increment drawn for the step (`thermal_noise`). Then the pick-offs read the
drive and sense coordinates about their rest positions (plus white noise), and the
electronics run at the step rate:

- drive demodulator: 2 LPF(z cos phi), 2 LPF(z sin phi) -> amplitude a and phase error
  e = sin(delta) for z = a cos(phi + delta) (lock-in detection);
- PLL: w = w_c + Kp e + Ki int(e). Near lock the phase obeys delta' = -delta / tau -
  (w - w_d) (tau = 2 Q / w_d, the drive mode's envelope time constant), so the loop's
  characteristic polynomial is s^2 + (1/tau + Kp) s + Ki: Ki = w_p^2 and
  Kp = 2 zeta w_p - 1/tau place both poles at natural frequency w_p, damping zeta = 0.71
  (a pole-zero cancellation of 1/tau would leave that slow pole in the response to
  disturbances entering the drive);
- AGC: V_ac = Kp' err + Ki' int(err), err = (X_set - a) / X_set, against the envelope
  tau X' = G V_ac - X: s^2 + (1 + G Kp') / tau s + G Ki' / tau with the same placement;
  conditional integration (no windup) and the limits -supply <= V_ac <= supply: a negative
  V_ac drives in antiphase and brakes an overshoot, which a high-Q drive (tau = 32 s at
  Q 2e5) would otherwise wait out at V_ac = 0; only while the motion is in phase with the
  NCO (2 LPF(z cos phi) > 0), since in antiphase it would pump the motion; below the PLL's
  gate the NCO goes back to its start frequency, so that it does not stay at a rail;
- sense demodulator: I = 2 LPF(y r_I), Q = 2 LPF(y r_Q) with r_I = Re(R e^{j phi}) and
  r_Q = Re(j R e^{j phi}), R the unit phasor of the Coriolis response, so that I / SF is
  the rate (`gyro_response`).
Every n_sub steps one output sample is written. A step that ends in contact (pull-in)
freezes the body at rest where it was before that step (the last state free of contact,
within one step's travel of it); the electronics keep running.
"""

import numpy as np

from memsgyro_sim.jit import kernel
from memsgyro_sim.model.equations_of_motion import gap_fraction, generalized_loads
from memsgyro_sim.sim.filters import sos_step
from memsgyro_sim.sim.integrator import in_contact, lawson_step
from memsgyro_sim.sim.simd_products import column_products

# Indices into the parameter vector p (constants of a run).
P_H, P_NSUB, P_MODE, P_SRC, P_XSET, P_KP_PLL, P_KI_PLL, P_KP_AGC, P_KI_AGC = range(9)
P_WC, P_RR, P_RI, P_SF, P_ID, P_IS, P_CONTACT, P_LOCK_PH, P_LOCK_AMP, P_LOCK_HOLD = range(9, 19)
P_DT_OUT, P_GATE, P_WDEV, P_DEQ, P_SEQ, P_POL = range(19, 25)
N_PARAMS = 25
# Indices into the scalar state s (carried from call to call).
S_PHI, S_W, S_PLL, S_AGC, S_VAC, S_LOCK, S_PULLED, S_E, S_AMP, S_T = range(10)
S_DI, S_DQ, S_SI, S_SQ = range(10, 14)
N_STATE = 14
# Indices into the command vector c.
C_RATE, C_FORCE, C_VDC, C_VDRIVE = 0, 3, 6, 7
N_CMD = 8
MODE_CLOSED, MODE_OPEN, MODE_DIRECT = 0, 1, 2


def scratch(n_elements: int, n_sources: int, prop) -> tuple:
    """The buffers gyro_loop works in (kernels allocate nothing)."""
    s = len(prop.c)
    return (np.zeros((n_elements, 6)), np.empty((s, n_sources)), np.empty((s, 3)),
            np.empty((s, 3)), np.empty((s, 3)), prop.work(), np.empty(12))


def draws_per_step(noise: tuple) -> int:
    """How many of `gyro_loop`'s normals one step takes, for its `noise` argument."""
    on, thermal = noise[0], noise[1]
    return thermal.shape[0] + 2 * int(on[0]) + int(on[1])


@kernel
def _finite(y):
    """No nan or inf in y."""
    for v in y:
        if not np.isfinite(v):
            return False
    return True


@kernel
def gyro_loop(y, s, fr, zd, zs, p, c, vbase, vtab, dev, prop, y_ref, phi_stage, phi_full,
              sos_d, sos_s, normals, noise, scratch, j0, j1,
              o_t, o_rate, o_quad, o_truth, o_amp, o_freq, o_vac, o_lock, o_pos, o_vel,
              o_effort, o_pulled, o_gap):
    """Advance the output samples j0 .. j1 - 1 (rows of the o_ arrays); y, s, fr, zd, zs
    are updated in place.

    fr (3, 2) holds the applied frame rate and its derivative per axis; phi_stage[i] and
    phi_full propagate the filter's error state (W - W_cmd, dW/dt) to stage i and over h.
    prop, y_ref: the Lawson step's propagators and linearisation point; vtab (steps,
    stages) the direct-drive waveform at the stage times of the whole call (samples from
    0), or empty; scratch from `scratch`. noise = (switches (2,) for readout and drive
    voltage; the factor G of the Brownian state increment over a step by columns, G^T
    (r, 12), added after the step as G z for r standard normals z (`thermal_noise`; r = 0
    without thermomechanical noise); the two pick-offs' standard deviations (2,); the drive
    voltage's (1,)). normals: the standard normals of these samples' steps, taken
    `draws_per_step` at a time in that order: z, the two pick-offs' (readout on), the drive
    voltage's (its noise on).
    """
    h = p[P_H]
    n_sub = int(p[P_NSUB])
    i_d, i_s = int(p[P_ID]), int(p[P_IS])
    src = int(p[P_SRC])
    nodes = prop[0]
    n_st = nodes.shape[0]
    zero_noise, volts, acc, rate, racc, work, y_new = scratch
    on, thermal, ro_std, v_std = noise
    n_th = thermal.shape[0]             # normals per step for the Brownian increment
    for i in range(n_st):
        for k in range(vbase.shape[0]):
            volts[i, k] = vbase[k]
        for a in range(3):
            acc[i, a] = -c[C_FORCE + a]         # the body sees a_F - g = specific force
    direct = p[P_MODE] == MODE_DIRECT
    two_pi = 2.0 * np.pi
    sph = np.sin(s[S_PHI])
    step = j0 * n_sub
    q = 0                                   # the next of `normals`
    for j in range(j0, j1):
        for _ in range(n_sub):
            # This step's noise: the Brownian increment's normals z = normals[q_z:q_z + n_th],
            # pick-off and voltage samples.
            q_z = q
            q += n_th
            n_d = n_s = n_v = 0.0
            if on[0]:
                n_d = normals[q] * ro_std[0]
                n_s = normals[q + 1] * ro_std[1]
                q += 2
            if on[1]:
                n_v = normals[q] * v_std[0]
                q += 1
            # Frame rate and drive voltage at the stage times (exact filter update); the
            # NCO phase at the step's end, wrapped to [0, 2 pi), also serves the detectors.
            phi, w = s[S_PHI], s[S_W]
            phi_end = phi + w * h
            phi_end -= two_pi * np.floor(phi_end / two_pi)
            cph_end, sph_end = np.cos(phi_end), np.sin(phi_end)
            for i in range(n_st):
                for a in range(3):
                    e0 = fr[a, 0] - c[C_RATE + a]
                    rate[i, a] = (c[C_RATE + a] + phi_stage[i, 0, 0] * e0
                                  + phi_stage[i, 0, 1] * fr[a, 1])
                    racc[i, a] = phi_stage[i, 1, 0] * e0 + phi_stage[i, 1, 1] * fr[a, 1]
                # The NCO's V_dc + polarity V_ac sin(phi), or the direct command / waveform.
                if not direct:
                    sn = (sph if nodes[i] == 0.0 else sph_end if nodes[i] == 1.0
                          else np.sin(phi + nodes[i] * w * h))
                    v_d = c[C_VDC] + p[P_POL] * s[S_VAC] * sn
                else:
                    v_d = vtab[step, i] if vtab.shape[0] > 0 else c[C_VDRIVE]
                volts[i, src] = v_d + n_v
            for a in range(3):
                e0 = fr[a, 0] - c[C_RATE + a]
                w_new = c[C_RATE + a] + phi_full[0, 0] * e0 + phi_full[0, 1] * fr[a, 1]
                fr[a, 1] = phi_full[1, 0] * e0 + phi_full[1, 1] * fr[a, 1]
                fr[a, 0] = w_new
            if s[S_PULLED] == 0.0:
                for k in range(12):
                    y_new[k] = y[k]
                lawson_step(y_new, y_ref, h, prop, dev, zero_noise, volts, acc, rate, racc,
                            work)
                column_products(thermal, 0, n_th, 12, normals, q_z, 1.0, y_new, 0, True)  # += G z
                if in_contact(y_new, dev, p[P_CONTACT]) or not _finite(y_new):
                    # Pull-in: a step under the snapping force may carry the body far past
                    # the electrode; hold it where it last was free, at rest.
                    s[S_PULLED] = 1.0
                    for k in range(6, 12):
                        y[k] = 0.0
                else:
                    for k in range(12):
                        y[k] = y_new[k]
            phi = phi_end
            s[S_PHI] = phi
            s[S_T] += h
            step += 1
            # Pick-offs and lock-in detection of the drive.
            zm = y[i_d] - p[P_DEQ] + n_d     # AC-coupled pick-offs
            ym = y[i_s] - p[P_SEQ] + n_s
            cph, sph = cph_end, sph_end
            s[S_DI] = sos_step(sos_d, zd[0], 2.0 * zm * cph)
            s[S_DQ] = sos_step(sos_d, zd[1], 2.0 * zm * sph)
            amp = np.sqrt(s[S_DI] ** 2 + s[S_DQ] ** 2)
            e = -s[S_DQ] / amp if amp > 0.0 else 0.0
            s[S_AMP], s[S_E] = amp, e
            if p[P_MODE] == MODE_CLOSED:
                if amp > p[P_GATE] * p[P_XSET]:
                    s[S_PLL] += e * h
                    w_new = p[P_WC] + p[P_KP_PLL] * e + p[P_KI_PLL] * s[S_PLL]
                    s[S_W] = min(max(w_new, p[P_WC] - p[P_WDEV]), p[P_WC] + p[P_WDEV])
                else:                           # no motion to lock to: back to the start
                    s[S_PLL] = 0.0
                    s[S_W] = p[P_WC]
                err = (p[P_XSET] - amp) / p[P_XSET]
                v = p[P_KP_AGC] * err + p[P_KI_AGC] * s[S_AGC]
                # A negative V_ac brakes only a motion in phase with the NCO (in antiphase it
                # would pump it, and the PLL's detector has the wrong sign there too).
                low = -c[C_VDRIVE] if s[S_DI] > 0.0 else 0.0
                if not ((v >= c[C_VDRIVE] and err > 0.0) or (v <= low and err < 0.0)):
                    s[S_AGC] += err * h
                s[S_VAC] = min(max(v, low), c[C_VDRIVE])
            else:
                s[S_VAC] = c[C_VDRIVE] if p[P_MODE] == MODE_OPEN else 0.0
            # Synchronous demodulation of the sense pick-off.
            r_i = p[P_RR] * cph - p[P_RI] * sph
            r_q = -p[P_RI] * cph - p[P_RR] * sph
            s[S_SI] = sos_step(sos_s, zs[0], 2.0 * ym * r_i)
            s[S_SQ] = sos_step(sos_s, zs[1], 2.0 * ym * r_q)
        # One output sample.
        ok = (abs(s[S_E]) < p[P_LOCK_PH]
              and abs(s[S_AMP] - p[P_XSET]) < p[P_LOCK_AMP] * p[P_XSET])
        s[S_LOCK] = s[S_LOCK] + p[P_DT_OUT] if (ok and p[P_MODE] == MODE_CLOSED) else 0.0
        o_t[j] = s[S_T]
        o_rate[j] = s[S_SI] / p[P_SF]
        o_quad[j] = s[S_SQ] / p[P_SF]
        for a in range(3):
            o_truth[j, a] = fr[a, 0]
        o_amp[j] = s[S_AMP]
        o_freq[j] = s[S_W] / (2.0 * np.pi)
        o_vac[j] = s[S_VAC]
        o_lock[j] = s[S_LOCK] >= p[P_LOCK_HOLD] and s[S_LOCK] > 0.0
        for k in range(6):
            o_pos[j, k] = y[k]
            o_vel[j, k] = y[6 + k]
        F, T = generalized_loads(y, dev, zero_noise, volts[n_st - 1])
        for a in range(3):
            o_effort[j, a] = T[a]
            o_effort[j, 3 + a] = F[a]
        o_pulled[j] = s[S_PULLED] != 0.0
        o_gap[j] = gap_fraction(y, dev)
