"""The device's right-hand side dy/dt = f(y; voltages, frame motion, noise) as one callable.

`Dynamics` binds a DeviceModel's arrays to the compiled kernel of
`equations_of_motion.rhs`; every integrator (the fast fixed-step one, scipy's reference
solvers, the modal and pull-in analyses) evaluates the equations through it.
"""

from __future__ import annotations

import numpy as np

from memsgyro_sim.model.assembly import DeviceModel
from memsgyro_sim.model.electrostatics import min_gap_fraction
from memsgyro_sim.model.equations_of_motion import generalized_loads, rhs
from memsgyro_sim.model.kinematics import rotation_matrix

ZERO3 = np.zeros(3)


class Dynamics:
    """f(y, volts, a_F, W_F, G_F, noise) for one device; SI units, frame axes for inputs."""

    def __init__(self, model: DeviceModel):
        self.model = model
        m = model
        self.n_sources = len(m.source_names)
        self.zero_noise = np.zeros((len(m.el_rho), 6))
        self.zero_volts = np.zeros(self.n_sources)
        self.floor = 0.5 * m.device.contact_gap_fraction
        self.inertia_inv = np.linalg.inv(m.inertia)
        self._args = (m.mass, m.inertia, self.inertia_inv, m.cg, m.el_rho, m.el_K, m.el_C)
        e = m.electrodes
        self._el = (e.rho, e.weight, e.axis, e.sign, e.gap, e.source)
        # Everything `equations_of_motion.rhs` needs besides state, noise and inputs, for
        # compiled callers (integrator.device_rhs).
        self.kernel_args = (*self._args, *self._el, self.floor)

    def __call__(self, y, volts=None, a_frame=ZERO3, w_frame=ZERO3, g_frame=ZERO3, noise=None):
        return rhs(y, *self._args, self.zero_noise if noise is None else noise, *self._el,
                   self.floor, self.zero_volts if volts is None else volts,
                   a_frame, w_frame, g_frame)

    def loads(self, y, volts=None, noise=None):
        """(force in frame axes [N], torque about the CG in body axes [N m])."""
        m = self.model
        return generalized_loads(y, m.el_rho, m.el_K, m.el_C,
                                 self.zero_noise if noise is None else noise, *self._el,
                                 self.zero_volts if volts is None else volts, self.floor)

    def min_gap_fraction(self, y) -> float:
        """Smallest electrode gap over nominal; below contact_gap_fraction means contact."""
        e = self.model.electrodes
        if not len(e.gap):
            return np.inf
        return min_gap_fraction(rotation_matrix(y[0:3]), y[3:6], e.rho, e.axis, e.sign, e.gap)

    def in_contact(self, y) -> bool:
        return self.min_gap_fraction(y) < self.model.device.contact_gap_fraction
