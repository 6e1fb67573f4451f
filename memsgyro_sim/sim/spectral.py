"""e^{tL} at many times, and the integral of e^{sL} Q e^{sL^T}, from one eigendecomposition.

Every relinearisation of the gyro (when the commanded rate moves) needs the Lawson step's
exponentials of one L at a dozen times and the Brownian increment's covariance
Q_d = int_0^h e^{sL} Q e^{sL^T} ds. With L balanced by a diagonal D and diagonalised,
D^-1 L D = V diag(lam) V^-1, all of them follow from that one eig:

    e^{tL} = D V diag(e^{t lam}) V^-1 D^-1   (Moler & Van Loan 2003, SIAM Rev. 45:3, method 14)
    Q_d = D V (W o Phi) V^H D,  W = V^-1 D^-1 Q D^-1 V^-H,  Phi_ij = h phi1(h (lam_i + conj lam_j))

(the second by integrating entry by entry in the eigenbasis; phi1(x) = (e^x - 1) / x).
The exponentials are within about cond(V) round-offs of exact, Q_d within about cond(V)^2
(V^-1 enters it twice). Beyond EXP_COND_LIMIT, resp. NOISE_COND_LIMIT (a nearly defective
L: a critically damped mode) scipy's expm (scaling and squaring, Al-Mohy & Higham 2009)
and Van Loan's block exponential (1978, IEEE Trans. Autom. Control 23:395) are used
instead, ten times slower. midos_gyro's balanced L has cond(V) ~2.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import expm
from scipy.linalg.lapack import dgebal

# Largest cond(V) (1-norm, V's columns of unit length) for which the eigenbasis is used,
# so that the results stay within ~1e-12 of exact: measured 7e-13 for e^{tL} at cond 1e4,
# and for Q_d ~eps cond^2 / 5 (1.2e-11 measured at cond 450, so ~4e-13 at 100).
EXP_COND_LIMIT, NOISE_COND_LIMIT = 1e4, 1e2


class Spectrum:
    """The eigendecomposition of a real square L, balanced first (LAPACK's dgebal, called
    directly: scipy's matrix_balance wraps it in 25 us of Python; a diagonal D of powers of
    2 that evens out the norms of rows and columns, which for a state matrix of metres,
    radians and their rates lowers cond(V) from ~1e6 to ~1)."""

    def __init__(self, L: np.ndarray):
        self.L = L = np.asarray(L, float)
        balanced, _, _, self.d, info = dgebal(L, scale=1, permute=0)
        if info != 0:
            raise ValueError(f'LAPACK dgebal failed (info {info}) on L')
        self.lam, V = np.linalg.eig(balanced)
        try:
            Vi = np.linalg.inv(V)
            self.cond = float(np.abs(V).sum(0).max() * np.abs(Vi).sum(0).max())
        except np.linalg.LinAlgError:
            Vi, self.cond = None, np.inf
        self.V, self.Vi = V, Vi

    @property
    def max_damping_rate(self) -> float:
        """max(0, -min Re lam) [1/s]: how fast e^{-tL} may grow."""
        return max(0.0, -float(self.lam.real.min()))

    def exp(self, times, order=None) -> np.ndarray:
        """(len(times), n, n): e^{t L} for each t, rows and columns in `order` if given."""
        order = np.arange(self.L.shape[0]) if order is None else np.asarray(order)
        return self.exp_entries(times, *np.meshgrid(order, order, indexing='ij'))

    def exp_entries(self, times, rows, cols) -> np.ndarray:
        """(len(times),) + rows.shape: e^{t L}[rows, cols] for each t (index arrays of one
        shape), each entry as sum_k V_rk e^{t lam_k} (V^-1)_kc scaled by d_r / d_c."""
        times = np.asarray(times, float)
        if self.cond > EXP_COND_LIMIT:
            return np.array([expm(t * self.L)[rows, cols] for t in times])
        r, c = np.ravel(rows), np.ravel(cols)
        E = ((self.V[r] * self.Vi[:, c].T) @ np.exp(np.multiply.outer(self.lam, times))).real
        E *= (self.d[r] / self.d[c])[:, None]
        return np.ascontiguousarray(E.T).reshape(times.shape + np.shape(rows))

    def noise_integral(self, Q: np.ndarray, h: float) -> np.ndarray:
        """int_0^h e^{sL} Q e^{sL^T} ds for a symmetric Q."""
        if self.cond > NOISE_COND_LIMIT:
            return _van_loan(self.L, Q, h, self.max_damping_rate)
        d, V, Vi = self.d, self.V, self.Vi
        W = Vi @ (Q / np.outer(d, d)) @ Vi.conj().T
        x = h * (self.lam[:, None] + self.lam.conj()[None, :])
        tiny = np.abs(x) < 1e-300
        phi1 = np.where(tiny, 1.0, np.expm1(x) / np.where(tiny, 1.0, x))
        S = (V @ (W * (h * phi1)) @ V.conj().T).real * np.outer(d, d)
        return 0.5 * (S + S.T)


def _van_loan(L: np.ndarray, Q: np.ndarray, h: float, sigma: float) -> np.ndarray:
    """The same integral by Van Loan's block exponential at h / 2^k, then k doublings
    Q(2t) = Q(t) + e^{tL} Q(t) e^{tL^T}: the block holds e^{-tL}, which grows like
    e^{t sigma} (sigma the fastest damping rate), so t is halved until t sigma <= 1; the
    doublings add positive terms only."""
    n = L.shape[0]
    k = int(np.ceil(np.log2(h * sigma))) if h * sigma > 1.0 else 0
    t = h / 2 ** k
    M = np.zeros((2 * n, 2 * n))
    M[:n, :n], M[:n, n:], M[n:, n:] = -L, Q, L.T
    F = expm(M * t)
    S = F[n:, n:].T @ F[:n, n:]
    P = F[n:, n:].T                                  # e^{tL}
    for _ in range(k):
        S = S + P @ S @ P.T
        P = P @ P
    return 0.5 * (S + S.T)
