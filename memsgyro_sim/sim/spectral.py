"""e^{tL} at many times, and the integral of e^{sL} Q e^{sL^T}, from one eigendecomposition.

Every relinearisation of the gyro (when the commanded rate moves) needs the Lawson step's
exponentials of one L at a dozen times and the Brownian increment's covariance
Q_d = int_0^h e^{sL} Q e^{sL^T} ds. With L scaled by a diagonal D (the states' typical
magnitudes) and diagonalised, D^-1 L D = V diag(lam) V^-1, all of them follow from that
one eig:

    e^{tL} = D V diag(e^{t lam}) V^-1 D^-1   (Moler & Van Loan 2003, SIAM Rev. 45:3, method 14)
    Q_d = D V (W o Phi) V^H D,  W = V^-1 D^-1 Q D^-1 V^-H,  Phi_ij = h phi1(h (lam_i + conj lam_j))

(the second by integrating entry by entry in the eigenbasis; phi1(x) = (e^x - 1) / x).
Their error is about cond(V) times round-off. For a nearly defective L (a critically
damped mode: cond(V) beyond COND_LIMIT) scipy's expm (scaling and squaring, Al-Mohy &
Higham 2009) and Van Loan's block exponential (1978, IEEE Trans. Autom. Control 23:395)
are used instead, ten times slower.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import expm, matrix_balance

# Largest cond(V) (1-norm, V's columns of unit length) for which the eigenbasis is used:
# then the exponentials are within ~1e4 round-offs (~1e-12) of the exact ones.
COND_LIMIT = 1e4


class Spectrum:
    """The eigendecomposition of a real square L, in the units `scales` (the states' typical
    magnitudes) or, without them, balanced (LAPACK's gebal through scipy's matrix_balance,
    a diagonal D that evens out the norms of rows and columns): either way a state matrix
    of metres, radians and their rates has cond(V) of 1e2 or less instead of ~1e6."""

    def __init__(self, L: np.ndarray, scales=None):
        self.L = L = np.asarray(L, float)
        if scales is None:
            _, (scales, _) = matrix_balance(L, permute=False, separate=True)
        self.d = d = np.asarray(scales, float)
        self.lam, V = np.linalg.eig(L / d[:, None] * d[None, :])
        try:
            Vi = np.linalg.inv(V)
            self.cond = float(np.abs(V).sum(0).max() * np.abs(Vi).sum(0).max())
        except np.linalg.LinAlgError:
            Vi, self.cond = None, np.inf
        self.V, self.Vi = V, Vi
        self.diagonal = self.cond <= COND_LIMIT

    @property
    def max_damping_rate(self) -> float:
        """max(0, -min Re lam) [1/s]: how fast e^{-tL} may grow."""
        return max(0.0, -float(self.lam.real.min()))

    def exp(self, times, order=None) -> np.ndarray:
        """(len(times), n, n): e^{t L} for each t, rows and columns in `order` if given."""
        times = np.asarray(times, float)
        order = np.arange(self.L.shape[0]) if order is None else np.asarray(order)
        if not self.diagonal:
            return np.array([expm(t * self.L)[np.ix_(order, order)] for t in times])
        d = self.d[order]
        E = ((self.V[order][None] * np.exp(np.multiply.outer(times, self.lam))[:, None, :])
             @ self.Vi[:, order])
        return d[:, None] * E.real / d[None, :]

    def noise_integral(self, Q: np.ndarray, h: float) -> np.ndarray:
        """int_0^h e^{sL} Q e^{sL^T} ds for a symmetric Q."""
        if not self.diagonal:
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
