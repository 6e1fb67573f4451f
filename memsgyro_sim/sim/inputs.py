"""What drives the device: electrode voltages and the frame's prescribed motion over time."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from memsgyro_sim.sim.waveforms import Constant, Waveform

ZERO3 = (Constant(0.0), Constant(0.0), Constant(0.0))


@dataclass
class Inputs:
    """Voltage per source [V] and frame acceleration [m/s^2] / angular rate [rad/s] per axis.

    The frame's angular acceleration G_F is the time derivative of its rate, taken
    analytically from each waveform (a step is a jump in W_F at a breakpoint).
    """

    sources: list[str]
    voltages: dict[str, Waveform] = field(default_factory=dict)
    frame_rate: tuple[Waveform, Waveform, Waveform] = ZERO3
    frame_acceleration: tuple[Waveform, Waveform, Waveform] = ZERO3

    def __post_init__(self):
        unknown = set(self.voltages) - set(self.sources)
        if unknown:
            raise KeyError(f'unknown voltage source(s) {sorted(unknown)}; the device has '
                           f'{self.sources}')

    def volts(self, t: float) -> np.ndarray:
        out = np.zeros(len(self.sources))
        for name, w in self.voltages.items():
            out[self.sources.index(name)] = w(t)
        return out

    def frame(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(a_F, W_F, G_F) at time t, frame axes."""
        a = np.array([w(t) for w in self.frame_acceleration])
        w = np.array([w(t) for w in self.frame_rate])
        g = np.array([wf.derivative(t) for wf in self.frame_rate])
        return a, w, g

    def breakpoints(self, t0: float, t1: float) -> list[float]:
        pts = set()
        for w in list(self.voltages.values()) + list(self.frame_rate) + list(
                self.frame_acceleration):
            pts.update(w.breakpoints(t0, t1))
        return sorted(pts)

