"""Modal analysis: linearise about the static equilibrium and list every mode."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from memsgyro_sim.analysis.equilibrium import stable_equilibrium
from memsgyro_sim.model.dynamics import Dynamics, require_dynamics
from memsgyro_sim.model.gyro_config import DOF_NAMES

ZERO3 = np.zeros(3)


@dataclass
class Mode:
    """One mode: frequency [Hz], damping ratio [1], Q [1], dominant degree of freedom."""

    frequency_hz: float
    damping_ratio: float
    q: float
    dominant_dof: str

    def to_dict(self) -> dict:
        return asdict(self)


def modes(dyn: Dynamics, volts=None, w_frame=ZERO3, a_frame=ZERO3) -> tuple[list[Mode], np.ndarray]:
    """Modes of the equations linearised about equilibrium, sorted by frequency.

    Eigenvalues lambda of the 12x12 Jacobian come in pairs; each pair is a mode with
    frequency |Im lambda| / 2 pi (for damped modes the damped natural frequency
    omega_n sqrt(1 - zeta^2)), damping ratio -Re lambda / |lambda| and Q = 1 / (2 zeta).
    The dominant DOF is the one holding the largest share of the mode's kinetic energy
    (M_ii |v_i|^2 with the rest mass matrix). Returns the modes and the equilibrium;
    NoEquilibrium (`stable_equilibrium`) beyond pull-in.

    dyn: ``Dynamics(DeviceModel.from_device(load_device(name)))``; volts: one DC voltage
    per source [V], in the order of ``dyn.model.source_names`` (None: all 0 V); w_frame,
    a_frame: the frame's constant rate [rad/s] and acceleration [m/s^2], 3 each.
    """
    x_eq, J = stable_equilibrium(require_dynamics(dyn), volts, a_frame, w_frame)
    return jacobian_modes(dyn, J), x_eq


def jacobian_modes(dyn: Dynamics, J: np.ndarray) -> list[Mode]:
    """The modes of the Jacobian J at an equilibrium of dyn, sorted by frequency (`modes`)."""
    lam, vec = np.linalg.eig(J)
    M = np.diag(dyn.model.mass_matrix)
    dominant = [DOF_NAMES[int(np.argmax(M * np.abs(vec[:6, k]) ** 2))] for k in range(12)]
    out = []
    for k in np.flatnonzero(lam.imag > 0):
        zeta = -lam[k].real / abs(lam[k])
        out.append(Mode(float(lam[k].imag / (2 * np.pi)), float(zeta), _q(zeta), dominant[k]))
    # Overdamped modes: two real eigenvalues with the same dominant DOF, l1 l2 = wn^2,
    # l1 + l2 = -2 zeta wn.
    real = [k for k in np.flatnonzero(lam.imag == 0)]
    for dof in DOF_NAMES:
        ks = [k for k in real if dominant[k] == dof]
        for a, b in zip(ks[0::2], ks[1::2]):
            wn = np.sqrt(lam[a].real * lam[b].real)
            zeta = float(-(lam[a].real + lam[b].real) / (2 * wn))
            out.append(Mode(0.0, zeta, _q(zeta), dof))
    return sorted(out, key=lambda m: m.frequency_hz)


def _q(zeta: float) -> float:
    return float(1 / (2 * zeta)) if zeta > 0 else float('inf')
