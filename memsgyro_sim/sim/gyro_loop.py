"""The compiled gyro loop: physics steps interleaved with the drive and sense electronics.

Per integrator step h: the drive voltage of the step's three RK4 stage times comes from the
numerically controlled oscillator (phase phi, frequency w), the frame rate from the
critically damped command filter, and one Lawson-RK4 step of the full equations
(`integrator.lawson_step`, the single source of the dynamics) advances the body. Then the
pick-offs read the drive and sense coordinates about their rest positions (plus white noise), and the electronics run
at the step rate:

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
  conditional integration (no windup) and the limits 0 <= V_ac <= supply;
- sense demodulator: I = 2 LPF(y r_I), Q = 2 LPF(y r_Q) with r_I = Re(R e^{j phi}) and
  r_Q = Re(j R e^{j phi}), R the unit phasor of the Coriolis response, so that I / SF is
  the rate (`gyro_response`).
Every n_sub steps one output sample is written. A step that ends in contact (pull-in)
freezes the body at the contact state with zero velocity; the electronics keep running.
"""

import numpy as np

from memsgyro_sim.jit import kernel
from memsgyro_sim.model.electrostatics import min_gap_fraction
from memsgyro_sim.model.equations_of_motion import generalized_loads
from memsgyro_sim.model.kinematics import rotation_matrix
from memsgyro_sim.sim.filters import sos_step
from memsgyro_sim.sim.integrator import in_contact, lawson_step

# Indices into the parameter vector p (constants of a run).
P_H, P_NSUB, P_MODE, P_SRC, P_XSET, P_KP_PLL, P_KI_PLL, P_KP_AGC, P_KI_AGC = range(9)
P_WC, P_RR, P_RI, P_SF, P_ID, P_IS, P_CONTACT, P_LOCK_PH, P_LOCK_AMP, P_LOCK_HOLD = range(9, 19)
P_DT_OUT, P_GATE, P_WDEV, P_DEQ, P_SEQ = range(19, 24)
N_PARAMS = 24
# Indices into the scalar state s (carried from call to call).
S_PHI, S_W, S_PLL, S_AGC, S_VAC, S_LOCK, S_PULLED, S_E, S_AMP, S_T = range(10)
S_DI, S_DQ, S_SI, S_SQ = range(10, 14)
N_STATE = 14
# Indices into the command vector c.
C_RATE, C_FORCE, C_VDC, C_VDRIVE = 0, 3, 6, 7
N_CMD = 8
MODE_CLOSED, MODE_OPEN, MODE_DIRECT = 0, 1, 2


@kernel
def _drive_volts(p, c, s_vac, phi, vbase, vtab, k, noise_v):
    v = vbase.copy()
    if p[P_MODE] == MODE_DIRECT:
        v[int(p[P_SRC])] = (vtab[k] if vtab.shape[0] > 0 else c[C_VDRIVE]) + noise_v
    else:
        v[int(p[P_SRC])] = c[C_VDC] + s_vac * np.sin(phi) + noise_v
    return v


@kernel
def gyro_loop(y, s, fr, zd, zs, p, c, vbase, vtab, dev, E, Eh, L, phi_half, phi_full,
              sos_d, sos_s, n_el, n_ro, n_v,
              o_t, o_rate, o_quad, o_truth, o_amp, o_freq, o_vac, o_lock, o_pos, o_vel,
              o_effort, o_pulled, o_gap):
    """Advance o_t.shape[0] output samples; y, s, fr, zd, zs are updated in place.

    fr (3, 2) holds the applied frame rate and its derivative per axis; phi_half and
    phi_full propagate the filter's error state (W - W_cmd, dW/dt) over h/2 and h.
    """
    h = p[P_H]
    n_sub = int(p[P_NSUB])
    i_d, i_s = int(p[P_ID]), int(p[P_IS])
    acc = -c[C_FORCE:C_FORCE + 3]          # the body sees a_F - g = specific force
    zero_noise = np.zeros((dev[4].shape[0], 6))
    step = 0
    for j in range(o_t.shape[0]):
        for _ in range(n_sub):
            # Frame rate at the start, middle and end of the step (exact filter update).
            w0, g0 = fr[:, 0].copy(), fr[:, 1].copy()
            w1 = np.empty(3)
            g1 = np.empty(3)
            for a in range(3):
                e0 = fr[a, 0] - c[C_RATE + a]
                w1[a] = c[C_RATE + a] + phi_half[0, 0] * e0 + phi_half[0, 1] * fr[a, 1]
                g1[a] = phi_half[1, 0] * e0 + phi_half[1, 1] * fr[a, 1]
                w_new = c[C_RATE + a] + phi_full[0, 0] * e0 + phi_full[0, 1] * fr[a, 1]
                fr[a, 1] = phi_full[1, 0] * e0 + phi_full[1, 1] * fr[a, 1]
                fr[a, 0] = w_new
            phi, w = s[S_PHI], s[S_W]
            nv = n_v[step]
            v0 = _drive_volts(p, c, s[S_VAC], phi, vbase, vtab, 2 * step, nv)
            v1 = _drive_volts(p, c, s[S_VAC], phi + 0.5 * w * h, vbase, vtab, 2 * step + 1, nv)
            v2 = _drive_volts(p, c, s[S_VAC], phi + w * h, vbase, vtab, 2 * step + 2, nv)
            if s[S_PULLED] == 0.0:
                y_new = lawson_step(y, h, E, Eh, L, dev, n_el[step], v0, v1, v2, acc, acc, acc,
                                    w0, w1, fr[:, 0], g0, g1, fr[:, 1])
                if in_contact(y_new, dev, p[P_CONTACT]) or not np.all(np.isfinite(y_new)):
                    s[S_PULLED] = 1.0
                    y_new[6:12] = 0.0
                y[:] = y_new
            phi = (phi + w * h) % (2.0 * np.pi)
            s[S_PHI] = phi
            s[S_T] += h
            step_idx = step
            step += 1
            # Pick-offs and lock-in detection of the drive.
            zm = y[i_d] - p[P_DEQ] + n_ro[step_idx, 0]     # AC-coupled pick-offs
            ym = y[i_s] - p[P_SEQ] + n_ro[step_idx, 1]
            cph, sph = np.cos(phi), np.sin(phi)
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
                err = (p[P_XSET] - amp) / p[P_XSET]
                v = p[P_KP_AGC] * err + p[P_KI_AGC] * s[S_AGC]
                if not ((v >= c[C_VDRIVE] and err > 0.0) or (v <= 0.0 and err < 0.0)):
                    s[S_AGC] += err * h
                s[S_VAC] = min(max(v, 0.0), c[C_VDRIVE])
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
        o_truth[j] = fr[:, 0]
        o_amp[j] = s[S_AMP]
        o_freq[j] = s[S_W] / (2.0 * np.pi)
        o_vac[j] = s[S_VAC]
        o_lock[j] = s[S_LOCK] >= p[P_LOCK_HOLD] and s[S_LOCK] > 0.0
        o_pos[j] = y[0:6]
        o_vel[j] = y[6:12]
        F, T = generalized_loads(y, dev[4], dev[5], dev[6], zero_noise, dev[7], dev[8], dev[9],
                                 dev[10], dev[11], dev[12], v2, dev[13])
        o_effort[j, 0:3] = T
        o_effort[j, 3:6] = F
        o_pulled[j] = s[S_PULLED] != 0.0
        o_gap[j] = (min_gap_fraction(rotation_matrix(y[0:3]), y[3:6], dev[7], dev[9], dev[10],
                                     dev[11]) if dev[11].shape[0] > 0 else np.inf)
