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
from typing import Callable, Optional

import numpy as np
from scipy.integrate import solve_ivp
from scipy.linalg import expm

from memsgyro_sim.model.dynamics import Dynamics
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


class LawsonRK4:
    """Fixed-step integrating-factor RK4 for dy/dt = L y + N(t, y)."""

    def __init__(self, dynamics: Dynamics, dt: float):
        if not dt > 0:
            raise ValueError(f'time step must be > 0 s, got {dt}')
        self.dyn = dynamics
        self.L = dynamics.model.linear_system()
        self._set_dt(dt)

    def _set_dt(self, dt: float) -> None:
        self.dt = dt
        self.E = expm(self.L * dt)
        self.Eh = expm(self.L * dt / 2)

    def remainder(self, t: float, y: np.ndarray, inputs: Inputs, noise) -> np.ndarray:
        a, w, g = inputs.frame(t)
        return self.dyn(y, inputs.volts(t), a, w, g, noise) - self.L @ y

    def step(self, t: float, y: np.ndarray, inputs: Inputs, noise=None,
             h: Optional[float] = None) -> np.ndarray:
        """One step of size h (default dt) from (t, y); noise is held over the step."""
        if h is None or h == self.dt:
            E, Eh, h = self.E, self.Eh, self.dt
        else:
            E, Eh = expm(self.L * h), expm(self.L * h / 2)
        N = self.remainder
        k1 = N(t, y, inputs, noise)
        k2 = N(t + h / 2, Eh @ (y + h / 2 * k1), inputs, noise)
        ey = Eh @ y
        k3 = N(t + h / 2, ey + h / 2 * k2, inputs, noise)
        k4 = N(t + h, E @ y + h * (Eh @ k3), inputs, noise)
        return E @ y + h / 6 * (E @ k1 + 2 * Eh @ (k2 + k3) + k4)

    def run(self, inputs: Inputs, t_end: float, y0=None, t0: float = 0.0,
            sample_every: int = 1, stop_on_contact: bool = True,
            callback: Optional[Callable] = None) -> Trajectory:
        """Integrate from t0 to t_end; steps are shortened to land on input discontinuities."""
        y = np.zeros(12) if y0 is None else np.array(y0, float)
        breaks = inputs.breakpoints(t0, t_end) + [t_end]
        ts, ys = [t0], [y.copy()]
        t, n = t0, 0
        for b in breaks:
            while t < b - 1e-12 * max(1.0, abs(b)):
                h = min(self.dt, b - t)
                if b - (t + h) < 1e-9 * self.dt:
                    h = b - t
                y = self.step(t, y, inputs, h=h)
                t = b if h == b - t else t + h
                n += 1
                if stop_on_contact and self.dyn.model.electrodes.gap.size:
                    g = self.dyn.min_gap_fraction(y)
                    if g < self.dyn.model.device.contact_gap_fraction or not np.isfinite(g):
                        raise PullIn(t, y, g)
                if not np.all(np.isfinite(y)):
                    raise FloatingPointError(f'state became non-finite at t = {t:.6g} s')
                if n % sample_every == 0 or t >= t_end:
                    ts.append(t)
                    ys.append(y.copy())
                if callback is not None:
                    callback(t, y)
        return Trajectory(np.array(ts), np.array(ys))


def reference_solution(dynamics: Dynamics, inputs: Inputs, t_eval: np.ndarray, y0=None,
                       rtol: float = 1e-10, atol: float = 1e-20) -> Trajectory:
    """The same equations by scipy's DOP853 (adaptive, 8th order), for verification.

    The states are micro-scale (1e-6 m, 1e-3 rad), so atol defaults far below them and
    rtol controls the error. Input discontinuities restart the solver.
    """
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
