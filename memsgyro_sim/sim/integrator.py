"""Time integration: an integrating-factor (Lawson) RK4 stepper and a scipy reference.

The beams' axial and rotational modes sit tens of times above the 2-3 kHz working modes,
so explicit Runge-Kutta on the full equations would be limited by stability to tiny
steps. Splitting dy/dt = L y + N(t, y), with L the exact linearisation at rest
(`DeviceModel.linear_system`) and N the nonlinear remainder (large-rotation kinematics,
electrostatics, frame motion, noise), the stepper propagates L exactly with expm(L h) and
integrates N with classical RK4 in the integrating-factor variable (Lawson 1967,
"Generalized Runge-Kutta processes for stable systems with large Lipschitz constants",
SIAM J. Numer. Anal. 4:372). It is unconditionally stable for the linear structure and
fourth-order accurate in the remainder. `reference_solution` integrates the very same
right-hand side with scipy's DOP853 at tight tolerance for verification.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.integrate import solve_ivp
from scipy.linalg import expm

from memsgyro_sim.analysis.equilibrium import state_scales
from memsgyro_sim.jit import kernel
from memsgyro_sim.model.dynamics import Dynamics
from memsgyro_sim.model.electrostatics import min_gap_fraction
from memsgyro_sim.model.equations_of_motion import rhs
from memsgyro_sim.model.kinematics import rotation_matrix
from memsgyro_sim.sim.inputs import Inputs


class PullIn(RuntimeError):
    """The body touched an electrode (gap below contact_gap_fraction of nominal)."""

    def __init__(self, t: float, y: np.ndarray, gap_fraction: float):
        super().__init__(f'pull-in at t = {t:.6g} s: an electrode gap closed to '
                         f'{gap_fraction:.3g} of nominal')
        self.t, self.y, self.gap_fraction = t, y, gap_fraction


@dataclass
class Trajectory:
    """Sampled states: t [s] (n,), y (n, 12) in the order theta, x, y, z, then rates."""

    t: np.ndarray
    y: np.ndarray


@kernel
def device_rhs(y, dev, noise, volts, acc, rate, racc):
    """`equations_of_motion.rhs` with the device arrays packed as `Dynamics.kernel_args`."""
    return rhs(y, dev[0], dev[1], dev[2], dev[3], dev[4], dev[5], dev[6], noise, dev[7],
               dev[8], dev[9], dev[10], dev[11], dev[12], dev[13], volts, acc, rate, racc)


@kernel
def lawson_step(y, h, E, Eh, L, dev, noise, v0, v1, v2, a0, a1, a2, w0, w1, w2, g0, g1, g2):
    """One Lawson-RK4 step of size h from y; inputs (volts v, frame acceleration a, rate w,
    angular acceleration g) at the start, middle and end of the step; noise held over it.

    Integrating-factor RK4 (Lawson 1967): stage derivatives N = f - L y are carried with
    E = expm(L h) and Eh = expm(L h / 2), so L is integrated exactly.
    """
    k1 = device_rhs(y, dev, noise, v0, a0, w0, g0) - L @ y
    u = Eh @ (y + 0.5 * h * k1)
    k2 = device_rhs(u, dev, noise, v1, a1, w1, g1) - L @ u
    u = Eh @ y + 0.5 * h * k2
    k3 = device_rhs(u, dev, noise, v1, a1, w1, g1) - L @ u
    u = E @ y + h * (Eh @ k3)
    k4 = device_rhs(u, dev, noise, v2, a2, w2, g2) - L @ u
    return E @ y + h / 6.0 * (E @ k1 + 2.0 * (Eh @ (k2 + k3)) + k4)


@kernel
def in_contact(y, dev, contact):
    """Whether the smallest electrode gap over nominal is below `contact` (0 disables)."""
    if dev[11].shape[0] == 0 or contact <= 0.0:
        return False
    return min_gap_fraction(rotation_matrix(y[0:3]), y[3:6], dev[7], dev[9], dev[10],
                            dev[11]) < contact


@kernel
def lawson_steps(y, h, E, Eh, L, dev, noise, contact, volts, acc, rate, racc, out):
    """n = out.shape[0] steps from y with inputs tabulated at t0 + k h / 2, k = 0..2n.

    noise[i] is held over step i. Returns the index of the first step that ends in contact
    (smallest gap fraction below `contact`), or -1.
    """
    for i in range(out.shape[0]):
        s0, s1, s2 = 2 * i, 2 * i + 1, 2 * i + 2
        y = lawson_step(y, h, E, Eh, L, dev, noise[i], volts[s0], volts[s1], volts[s2],
                        acc[s0], acc[s1], acc[s2], rate[s0], rate[s1], rate[s2], racc[s0],
                        racc[s1], racc[s2])
        out[i] = y
        if in_contact(y, dev, contact):
            return i
    return -1


class LawsonRK4:
    """Fixed-step integrating-factor RK4 for dy/dt = L y + N(t, y)."""

    def __init__(self, dynamics: Dynamics, dt: float):
        if not dt > 0:
            raise ValueError(f'time step must be > 0 s, got {dt}')
        self.dyn = dynamics
        self.L = dynamics.model.linear_system()
        self.dt = dt
        self._props = {}

    def propagators(self, h: float) -> tuple[np.ndarray, np.ndarray]:
        """(expm(L h), expm(L h / 2)), cached per step size."""
        if h not in self._props:
            self._props[h] = (np.ascontiguousarray(expm(self.L * h)),
                              np.ascontiguousarray(expm(self.L * h / 2)))
        return self._props[h]

    def steps(self, y, h, volts, acc, rate, racc, noise=None, stop_on_contact=True):
        """Run len(volts) // 2 steps with tabulated inputs; returns (states, contact index)."""
        n = (volts.shape[0] - 1) // 2
        E, Eh = self.propagators(h)
        out = np.empty((n, 12))
        if noise is None:
            noise = np.zeros((n,) + self.dyn.zero_noise.shape)
        contact = self.dyn.model.device.contact_gap_fraction if stop_on_contact else 0.0
        hit = lawson_steps(np.asarray(y, float), h, E, Eh, self.L, self.dyn.kernel_args, noise,
                           contact, volts, acc, rate, racc, out)
        return out, hit

    def run(self, inputs: Inputs, t_end: float, y0=None, t0: float = 0.0,
            sample_every: int = 1, stop_on_contact: bool = True) -> Trajectory:
        """Integrate from t0 to t_end; steps are shortened to land on input discontinuities."""
        y = np.zeros(12) if y0 is None else np.array(y0, float)
        ts, ys = [np.array([t0])], [y[None, :]]
        edges = [t0] + inputs.breakpoints(t0, t_end) + [t_end]
        count = 0
        for a, b in zip(edges[:-1], edges[1:]):
            n_full = int(np.floor((b - a) / self.dt * (1 + 1e-12)))
            rest = (b - a) - n_full * self.dt
            pieces = [(self.dt, n_full)] + ([(rest, 1)] if rest > 1e-9 * self.dt else [])
            start = a
            for h, n in pieces:
                if n == 0:
                    continue
                tt = start + 0.5 * h * np.arange(2 * n + 1)
                # Evaluate just inside the segment at its ends, so jumps land on the edges.
                tt[0], tt[-1] = min(tt[0] + 1e-12 * h, b), tt[-1] - 1e-12 * h
                volts = np.array([inputs.volts(t) for t in tt]).reshape(len(tt), -1)
                frames = [inputs.frame(t) for t in tt]
                acc, rate, racc = (np.array([f[j] for f in frames]) for j in range(3))
                states, hit = self.steps(y, h, volts, acc, rate, racc,
                                         stop_on_contact=stop_on_contact)
                times = start + h * np.arange(1, n + 1)
                if hit >= 0:
                    raise PullIn(float(times[hit]), states[hit],
                                 self.dyn.min_gap_fraction(states[hit]))
                if not np.all(np.isfinite(states[-1])):
                    raise FloatingPointError(f'state became non-finite before t = {b:.6g} s')
                idx = np.arange(count + 1, count + n + 1)
                keep = idx % sample_every == 0
                ts.append(times[keep])
                ys.append(states[keep])
                count += n
                y = states[-1]
                start = start + n * h
        if ts[-1].size == 0 or ts[-1][-1] != start:
            ts.append(np.array([start]))
            ys.append(y[None, :])
        return Trajectory(np.concatenate(ts), np.concatenate(ys))


def reference_solution(dynamics: Dynamics, inputs: Inputs, t_eval: np.ndarray, y0=None,
                       rtol: float = 1e-10, atol=None) -> Trajectory:
    """The same equations by scipy's DOP853 (adaptive, 8th order), for verification.

    The states are micro-scale, so a plain absolute tolerance is either meaningless or makes
    the solver chase round-off in coordinates that stay near zero; atol defaults to rtol
    times each state's typical magnitude (`state_scales`). Input discontinuities restart
    the solver.
    """
    if atol is None:
        atol = rtol * state_scales(dynamics)
    y = np.zeros(12) if y0 is None else np.array(y0, float)
    t0, t1 = float(t_eval[0]), float(t_eval[-1])
    breaks = [t0] + inputs.breakpoints(t0, t1) + [t1]

    def f(t, yy):
        a, w, g = inputs.frame(t)
        return dynamics(yy, inputs.volts(t), a, w, g)

    out_t, out_y = [], []
    for a, b in zip(breaks[:-1], breaks[1:]):
        last = b == t1
        sel = t_eval[(t_eval >= a) & ((t_eval <= b) if last else (t_eval < b))]
        pts = np.unique(np.concatenate([sel, [b]]))
        sol = solve_ivp(f, (a, b), y, method='DOP853', rtol=rtol, atol=atol, t_eval=pts)
        if not sol.success:
            raise RuntimeError(f'reference integration failed: {sol.message}')
        keep = np.isin(sol.t, sel)
        out_t.append(sol.t[keep])
        out_y.append(sol.y.T[keep])
        y = sol.y[:, -1]
    return Trajectory(np.concatenate(out_t), np.concatenate(out_y))
