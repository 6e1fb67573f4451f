"""Time integration: integrating-factor (Lawson) Runge-Kutta steppers and a scipy reference.

The beams' axial and rotational modes sit tens of times above the 2-3 kHz working modes,
so explicit Runge-Kutta on the full equations would be limited by stability to tiny
steps. Splitting dy/dt = L (y - y_ref) + N(t, y), with L a linearisation (at rest,
`DeviceModel.linear_system`, or at an operating point y_ref) and N the remainder
(large-rotation kinematics, electrostatics, frame motion, noise) evaluated from the one
right-hand side as f - L (y - y_ref), the stepper propagates L exactly with matrix
exponentials and integrates N with an explicit Runge-Kutta tableau in the integrating-
factor variable (Lawson 1967, "Generalized Runge-Kutta processes for stable systems with
large Lipschitz constants", SIAM J. Numer. Anal. 4:372):

    U_i = e^{c_i h L} u_n + h sum_j a_ij e^{(c_i - c_j) h L} N_j,   N_j = N(t_n + c_j h, U_j)
    u_{n+1} = e^{h L} u_n + h sum_j b_j e^{(1 - c_j) h L} N_j,      u = y - y_ref.

`LawsonPropagators` lays the exponentials out in one of two equivalent forms (factored
at the step start, cheaper; or pairwise, with only forward exponentials, for strongly
damped modes). The method is unconditionally stable for the linear structure and has the
tableau's classical order in the remainder: `RK4` (Kutta 1901) for `LawsonRK4`, `DP5` (Dormand &
Prince 1980, J. Comput. Appl. Math. 6:19, fifth-order weights) for the gyro loop. The
kinematic rows of L are exactly [0 1] and y_ref is at rest, so N lives in the six
acceleration rows. `reference_solution` integrates the very same right-hand side with
scipy's DOP853 at tight tolerance for verification.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache
from itertools import combinations

import numpy as np
from scipy.integrate import solve_ivp

from memsgyro_sim.analysis.equilibrium import state_scales
from memsgyro_sim.jit import kernel, kernel_by_type
from memsgyro_sim.model.dynamics import Dynamics
from memsgyro_sim.model.equations_of_motion import gap_fraction, rhs
from memsgyro_sim.sim.inputs import Inputs
from memsgyro_sim.sim.simd_products import column_products
from memsgyro_sim.sim.spectral import Spectrum


class PullIn(RuntimeError):
    """The body touched an electrode (gap below contact_gap_fraction of nominal) in the step
    ending at t, with state y; the samples before it, the last state free of contact last,
    in `trajectory` where the run kept them."""

    def __init__(self, t: float, y: np.ndarray, gap_fraction: float, trajectory=None):
        super().__init__(f'pull-in at t = {t:.6g} s: an electrode gap closed to '
                         f'{gap_fraction:.3g} of nominal')
        self.t, self.y, self.gap_fraction = t, y, gap_fraction
        self.trajectory = trajectory


@dataclass
class Trajectory:
    """Sampled states: t [s] (n,), y (n, 12) in the order theta, x, y, z, then rates."""

    t: np.ndarray
    y: np.ndarray


@dataclass(frozen=True)
class Tableau:
    """An explicit Runge-Kutta method: increasing nodes c, coefficients a (strictly lower
    triangular), weights b; `order` its classical order."""

    name: str
    c: tuple
    a: tuple
    b: tuple
    order: int


RK4 = Tableau('classical Runge-Kutta (Kutta 1901)', (0.0, 0.5, 0.5, 1.0),
              ((), (0.5,), (0.0, 0.5), (0.0, 0.0, 1.0)), (1 / 6, 1 / 3, 1 / 3, 1 / 6), 4)
DP5 = Tableau('Dormand-Prince 5(4), fifth-order weights (Dormand & Prince 1980)',
              (0.0, 1 / 5, 3 / 10, 4 / 5, 8 / 9, 1.0),
              ((), (1 / 5,), (3 / 40, 9 / 40), (44 / 45, -56 / 15, 32 / 9),
               (19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729),
               (9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176, -5103 / 18656)),
              (35 / 384, 0.0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84), 5)


# The factored form multiplies stage derivatives by exp(-c h L), which grows like
# exp(c h sigma) for a mode damped at rate sigma; beyond this growth the pairwise form is used.
FACTORED_GROWTH_LIMIT = 1e3
# Couplings in L whose accelerations at typical amplitudes are below this fraction of a
# coordinate's own are moved to N, so that L may split into two uncoupled halves.
DECOUPLE_TOL = 1e-12
KINEMATIC_ROWS = np.c_[np.zeros((6, 6)), np.eye(6)]     # d(positions)/dt = rates


def coordinate_halves(L: np.ndarray, scales: np.ndarray):
    """Two sets of three coordinates (of 0..5) that L does not couple, or None.

    Coordinates a and b are coupled if |L[6 + a, k]| s_k exceeds DECOUPLE_TOL times
    |L[6 + a, a]| s_a + |L[6 + a, 6 + a]| s_{6+a} for k in {b, 6 + b}, or with a and b
    swapped (s: the states' typical magnitudes); the halves are unions of the connected
    groups (a symmetric device like midos_gyro: {theta1, y}, {theta2, x}, {theta3}, {z}).
    """
    own = np.abs(L[6:, :6].diagonal()) * scales[:6] + np.abs(L[6:, 6:].diagonal()) * scales[6:]
    cross = np.maximum(np.abs(L[6:, :6]) * scales[None, :6],
                       np.abs(L[6:, 6:]) * scales[None, 6:])
    strong = cross > DECOUPLE_TOL * own[:, None]
    reach = strong | strong.T | np.eye(6, dtype=bool)
    for _ in range(3):                  # reach^8: every path among six, the connected groups
        reach = reach @ reach
    groups = [np.flatnonzero(reach[g]).tolist() for g in sorted(set(reach.argmax(1).tolist()))]
    for k in range(1, len(groups)):
        for pick in combinations(groups, k):
            first = sorted(d for g in pick for d in g)
            if len(first) == 3:
                return first, sorted(set(range(6)) - set(first))
    return None


@cache
def _layout(halves: bool, rates_only: bool = False,
            accel_rows: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """(rows, cols): where the kernel's stored matrices take their entries from a permuted
    12 x 12 matrix M, transposed (columns first); M[rows, cols] is M so laid out.

    Whole: (12, 12), [k, r] <- M[r, k]. Halves: the two diagonal 6 x 6 blocks, (2, 6, 6),
    [b, k, r] <- M[6 b + r, 6 b + k]. rates_only keeps the columns of the rate slots (whole:
    6..11; each half: its last three), accel_rows the rows of the rate slots.
    """
    flat = np.arange(144).reshape(12, 12)
    if not halves:
        T = flat.T
        T = T[6:, :] if rates_only else T
        T = T[:, 6:] if accel_rows else T
    else:
        T = np.stack([flat[6 * b:6 * b + 6, 6 * b:6 * b + 6].T for b in range(2)])
        T = T[:, 3:, :] if rates_only else T
        T = T[..., 3:] if accel_rows else T
    rows, cols = np.divmod(np.ascontiguousarray(T), 12)
    rows.flags.writeable = cols.flags.writeable = False      # shared by every call
    return rows, cols


class LawsonPropagators:
    """The exponentials of one (L, h, tableau), laid out for `lawson_step`.

    Two equivalent forms of the module docstring's formulas. Factored (the integrating
    factor at the step start): N~_j = e^{-c_j h L} N_j, U_i = e^{c_i h L} (u_n + h sum_j
    a_ij N~_j), u_{n+1} = e^{h L} (u_n + h sum_j b_j N~_j): one full and one half product
    per stage. Pairwise: every e^{(c_i - c_j) h L} N_j separately, only forward
    exponentials, for devices whose damping would make e^{-c h L} grow beyond
    FACTORED_GROWTH_LIMIT over a step.

    With `scales` (the states' typical magnitudes) given and L splitting into two
    uncoupled halves (`coordinate_halves`), the kernel works in a permuted order of two
    blocks, [positions, rates] of three coordinates each, and every product is two 6 x 6
    ones; otherwise in the natural order with 12 x 12 products. The layout (`_layout`) is
    told apart by the arrays' dimensions, so each compiles to its own straight-line code.
    Those acting on N keep only its rate columns (N is zero in the kinematic rows).
    """

    def __init__(self, L: np.ndarray, h: float, tableau: Tableau, scales=None):
        L = np.array(L, float)
        if L.shape != (12, 12) or not np.array_equal(L[:6], KINEMATIC_ROWS):
            raise ValueError('L must be a 12 x 12 state matrix with kinematic rows [0 1]')
        if not (h > 0 and np.isfinite(h)):
            raise ValueError(f'time step must be > 0 s, got {h}')
        self.h, self.tableau = float(h), tableau
        split = None if scales is None else coordinate_halves(L, np.asarray(scales, float))
        self.coupled = split is None
        if split is None:
            self.perm = np.arange(12)
        else:
            first, second = split
            for a in first:
                for b in second:
                    L[6 + a, b] = L[6 + a, 6 + b] = L[6 + b, a] = L[6 + b, 6 + a] = 0.0
            self.perm = np.array(first + [6 + d for d in first] + second
                                 + [6 + d for d in second], np.int64)
        self.L = L
        c = np.array(tableau.c)
        s = len(c)
        a = np.zeros((s + 1, s))                    # row s: the weights b
        for i, row in enumerate(tableau.a):
            a[i, :len(row)] = row
        a[s] = tableau.b
        self.spectrum = Spectrum(L)                 # of the L propagated, natural order
        self.growth = float(np.exp(h * self.spectrum.max_damping_rate))
        self.factored = self.growth <= FACTORED_GROWTH_LIMIT
        self.c, self.a = c, a
        t = np.append(c, 1.0)                       # stage times, then the step's end
        exp = self.spectrum.exp_entries
        self.Pt = exp(h * t, *self._entries())
        if self.factored:
            self.Nt = exp(-h * c, *self._entries(rates_only=True))[:, None]
        else:
            pairs = [(i, j) for i in range(s + 1) for j in range(i) if a[i, j] != 0.0]
            into = exp(h * np.array([t[i] - c[j] for i, j in pairs]),
                       *self._entries(rates_only=True))               # one per pair (i, j)
            self.Nt = np.zeros((s + 1, s) + into.shape[1:])  # [i, j]: into stage i from j
            for (i, j), Eij in zip(pairs, into):
                self.Nt[i, j] = Eij
        self.Lt = L[self._entries(accel_rows=True)]
        self.args = (self.c, self.a, self.factored, self.perm, self.Pt, self.Nt, self.Lt)

    def _entries(self, rates_only=False, accel_rows=False) -> tuple[np.ndarray, np.ndarray]:
        """`_layout` of this layout in L's natural order."""
        rows, cols = _layout(not self.coupled, rates_only, accel_rows)
        return self.perm[rows], self.perm[cols]

    def work(self) -> np.ndarray:
        """A scratch buffer for `lawson_step`."""
        return np.empty((len(self.c) + 5, 12))

    def stage_times(self, t0: float, n: int) -> np.ndarray:
        """(n, s) times t0 + (k + c_i) h of the stages of n steps from t0."""
        return t0 + self.h * (np.arange(n)[:, None] + self.c[None, :])


def _mul(Mt, v, out):
    """out = M v for M as `_layout` (whole or halves); compiled, see `_mul_impl`."""


def _mul_add_rates(Mt, alpha, v, out):
    """out += alpha M v for v nonzero in the rate slots only, M's rate columns as
    `_layout`; compiled, see `_mul_add_rates_impl`."""


def _remainder(Lt, F, perm, U, out):
    """out = N = f - L u in the rate slots, zero in the position slots (the kinematic rows
    are exact); F is f in the natural order, L's acceleration rows as `_layout`."""


# The products run on vector registers (`simd_products.column_products`): `_layout` stores
# every matrix by columns, Mt[k] (whole) or Mt[b, k] (halves) the column that multiplies
# the vector's k-th entry (of block b), so both layouts are column products of fixed size.

@kernel_by_type(_mul)
def _mul_impl(Mt, v, out):
    if Mt.ndim == 2:
        def whole(Mt, v, out):
            column_products(Mt, 0, 12, 12, v, 0, 1.0, out, 0, False)
        return whole

    def halves(Mt, v, out):
        for b in range(2):
            column_products(Mt, 36 * b, 6, 6, v, 6 * b, 1.0, out, 6 * b, False)
    return halves


@kernel_by_type(_mul_add_rates)
def _mul_add_rates_impl(Mt, alpha, v, out):
    if Mt.ndim == 2:
        def whole(Mt, alpha, v, out):
            column_products(Mt, 0, 6, 12, v, 6, alpha, out, 0, True)
        return whole

    def halves(Mt, alpha, v, out):
        for b in range(2):
            column_products(Mt, 18 * b, 3, 6, v, 6 * b + 3, alpha, out, 6 * b, True)
    return halves


@kernel_by_type(_remainder)
def _remainder_impl(Lt, F, perm, U, out):
    if Lt.ndim == 2:
        def whole(Lt, F, perm, U, out):
            column_products(Lt, 0, 12, 6, U, 0, 1.0, out, 6, False)     # L u
            for r in range(6):
                out[r] = 0.0
                out[6 + r] = F[6 + r] - out[6 + r]
        return whole

    def halves(Lt, F, perm, U, out):
        for b in range(2):
            o = 6 * b
            column_products(Lt, 18 * b, 6, 3, U, o, 1.0, out, o + 3, False)   # L u
            for r in range(3):
                out[o + r] = 0.0
                out[o + 3 + r] = F[perm[o + 3 + r]] - out[o + 3 + r]
    return halves


@kernel(inline=True)
def lawson_step(y, y_ref, h, prop, dev, noise, volts, acc, rate, racc, work):
    """One Lawson step of size h, y updated in place; work is (s + 5, 12) scratch.

    Inputs at the s stage times (rows of volts, frame acceleration acc, rate, angular
    acceleration racc); noise held over the step. In the order of `LawsonPropagators`,
    work[j] holds stage j's N (nonzero in the rate slots), or N~ in the factored form;
    there a stage at c = 0 needs no exponential, and a last stage at c = 1 none either,
    since e^{hL} e^{-hL} = 1 (its N is added after the final product).
    """
    c, a, factored, perm, Pt, Nt, Lt = prop
    s = c.shape[0]
    last_at_end = factored and c[s - 1] == 1.0
    u0, U, Y, F, V = work[s], work[s + 1], work[s + 2], work[s + 3], work[s + 4]
    for r in range(12):
        u0[r] = y[perm[r]] - y_ref[perm[r]]
    for i in range(s + 1):          # the stages, then (i = s) the step's end
        if factored:
            for r in range(12):
                V[r] = u0[r]
            # V += h sum_j a_ij work[j], the rows of work as the columns of one product
            column_products(work, 0, i - 1 if i == s and last_at_end else i, 12, a[i], 0, h,
                            V, 0, True)
            if i < s and c[i] == 0.0:
                for r in range(12):
                    U[r] = V[r]
            else:
                _mul(Pt[i], V, U)
        else:
            _mul(Pt[i], u0, U)
            for j in range(i):
                if a[i, j] != 0.0:
                    _mul_add_rates(Nt[i, j], h * a[i, j], work[j], U)
        if i == s:
            break
        for r in range(12):
            Y[perm[r]] = U[r] + y_ref[perm[r]]
        rhs(Y, dev, noise, volts[i], acc[i], rate[i], racc[i], F)
        _remainder(Lt, F, perm, U, V)
        if factored and c[i] != 0.0 and not (i == s - 1 and last_at_end):
            for r in range(12):
                work[i, r] = 0.0
            _mul_add_rates(Nt[i, 0], 1.0, V, work[i])
        else:
            for r in range(12):
                work[i, r] = V[r]
    if last_at_end:
        column_products(work, 12 * (s - 1), 1, 12, a[s], s - 1, h, U, 0, True)
    for r in range(12):
        y[perm[r]] = U[r] + y_ref[perm[r]]


@kernel(inline=True)
def in_contact(y, dev, contact):
    """Whether the smallest electrode gap over nominal is below `contact` (0 disables)."""
    return contact > 0.0 and gap_fraction(y, dev) < contact


@kernel
def lawson_steps(y, y_ref, h, prop, dev, noise, contact, volts, acc, rate, racc, out, work):
    """n = out.shape[0] steps from y (updated) with inputs tabulated per step and stage.

    noise[i] is held over step i; work is `lawson_step`'s scratch. Returns the index of the
    first step that ends in contact (smallest gap fraction below `contact`), or -1.
    """
    for i in range(out.shape[0]):
        lawson_step(y, y_ref, h, prop, dev, noise[i], volts[i], acc[i], rate[i], racc[i],
                    work)
        for r in range(12):
            out[i, r] = y[r]
        if in_contact(y, dev, contact):
            return i
    return -1


class LawsonRK4:
    """Fixed-step Lawson-RK4 for dy/dt = L y + N(t, y), L the linearisation at rest."""

    def __init__(self, dynamics: Dynamics, dt: float):
        if not dt > 0:
            raise ValueError(f'time step must be > 0 s, got {dt}')
        self.dyn = dynamics
        self.L = dynamics.model.linear_system()
        self.dt = dt
        self._props = {}

    def propagators(self, h: float) -> LawsonPropagators:
        """The exponentials of L for step h, cached per step size."""
        if h not in self._props:
            self._props[h] = LawsonPropagators(self.L, h, RK4, state_scales(self.dyn))
        return self._props[h]

    def steps(self, y, h, volts, acc, rate, racc, noise=None, stop_on_contact=True):
        """len(volts) steps from y with inputs per step and stage, (n, 4, ...); returns
        (states, contact index)."""
        n = volts.shape[0]
        out = np.empty((n, 12))
        if noise is None:
            noise = np.zeros((n,) + self.dyn.zero_noise.shape)
        contact = self.dyn.model.device.contact_gap_fraction if stop_on_contact else 0.0
        prop = self.propagators(h)
        hit = lawson_steps(np.array(y, float), np.zeros(12), h, prop.args, self.dyn.kernel_args,
                           noise, contact, volts, acc, rate, racc, out, prop.work())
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
                # Inputs at the stage times, each distinct time evaluated once; evaluated
                # just inside the segment at its ends, so jumps land on the edges.
                tt, where = np.unique(self.propagators(h).stage_times(start, n),
                                      return_inverse=True)
                tt[0], tt[-1] = min(tt[0] + 1e-12 * h, b), tt[-1] - 1e-12 * h
                where = where.reshape(n, -1)
                volts = np.array([inputs.volts(t) for t in tt]).reshape(len(tt), -1)[where]
                frames = [inputs.frame(t) for t in tt]
                acc, rate, racc = (np.array([f[j] for f in frames])[where] for j in range(3))
                states, hit = self.steps(y, h, volts, acc, rate, racc,
                                         stop_on_contact=stop_on_contact)
                times = start + h * np.arange(1, n + 1)
                idx = np.arange(count + 1, count + n + 1)
                keep = idx % sample_every == 0
                if hit >= 0:
                    # The samples end with the last state free of contact: the step that
                    # closed the gap may carry the body through the electrode.
                    keep[hit:] = False
                    ts.append(times[keep])
                    ys.append(states[keep])
                    free = (times[hit - 1], states[hit - 1]) if hit > 0 else (start, y)
                    raise PullIn(float(times[hit]), states[hit],
                                 self.dyn.min_gap_fraction(states[hit]),
                                 _ending_with(ts, ys, *free))
                if not np.all(np.isfinite(states[-1])):
                    raise FloatingPointError(f'state became non-finite before t = {b:.6g} s')
                ts.append(times[keep])
                ys.append(states[keep])
                count += n
                y = states[-1]
                start = start + n * h
        return _ending_with(ts, ys, start, y)


def _ending_with(ts: list, ys: list, t: float, y: np.ndarray) -> Trajectory:
    """The sampled blocks (ts[0] holds the start) as one Trajectory whose last sample is
    (t, y): appended unless the last kept sample is that one already."""
    t_all, y_all = np.concatenate(ts), np.concatenate(ys)
    if t_all[-1] != t:
        t_all, y_all = np.r_[t_all, t], np.vstack([y_all, y])
    return Trajectory(t_all, y_all)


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
