"""From a sample's detector currents to each section's PR (Eq. 2), amplitude and noise.

The loops (``control.SectionBank``) act on what this gives them; the section
controller node, ``closed_loop`` and the chip tests share it.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .chip import ELEMENTARY_CHARGE
from .structure import SectionWiring

FloatArray = NDArray[np.float64]


class Measurement:
    """Turns detector currents into each section's PR (Eq. 2) and sinusoid amplitude."""

    def __init__(self, wiring: tuple[SectionWiring, ...]) -> None:
        kinds = np.array([w.kind for w in wiring])
        self._sensor = np.array([w.sensor for w in wiring], dtype=np.int64)
        self._total = np.array([w.total for w in wiring], dtype=np.int64).reshape(-1, 2)
        # A screen section's sinusoid has a phi section's amplitude (SectionWiring).
        self._phi = (kinds == 'phi') | (kinds == 'screen')
        self._theta = kinds == 'theta'
        first = [w.amplitude_detectors[0] if w.amplitude_detectors else 0 for w in wiring]
        second = [w.amplitude_detectors[1] if w.kind in ('phi', 'screen') else 0
                  for w in wiring]
        self._amp = np.array([first, second], dtype=np.int64).T.reshape(-1, 2)

    def __call__(self, currents: ArrayLike, dark: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Compute PRs and amplitudes from raw currents and the measured dark currents."""
        signal = np.asarray(currents, dtype=float) - np.asarray(dark, dtype=float)
        total = signal[self._total].sum(axis=1)
        lit = total > 0
        safe = np.where(lit, total, 1.0)
        prs = np.where(lit, signal[self._sensor] / safe, 0.5)
        p1 = np.clip(signal[self._amp[:, 0]], 0.0, None)
        p2 = np.clip(signal[self._amp[:, 1]], 0.0, None)
        inputs = p1 + p2
        phi_amp = np.sqrt(p1 * p2) / np.where(inputs > 0, inputs, 1.0)
        b2 = np.minimum(p1, np.clip(total, 0.0, None))
        theta_amp = np.where(lit, np.sqrt(b2 * np.clip(total - b2, 0.0, None)) / safe, 0.0)
        amplitudes = np.where(self._phi, phi_amp, np.where(self._theta, theta_amp, 0.5))
        return prs, amplitudes

    def pr_noise(self, currents: ArrayLike, dark: ArrayLike, dark_sigma: ArrayLike,
                 dt: float) -> FloatArray:
        r"""Return each section's PR reading noise (a standard deviation), from its detectors.

        A detector's variance is what the dark measurement showed (read noise,
        dark shot noise, ADC) plus the photocurrent's shot noise ``2 q I B``
        with ``B = 1/(2 dt)``; it is propagated through ``PR = s / T``.
        """
        signal = np.asarray(currents, dtype=float) - np.asarray(dark, dtype=float)
        variance = (np.asarray(dark_sigma, dtype=float) ** 2
                    + 2 * ELEMENTARY_CHARGE * np.clip(signal, 0.0, None) / (2 * dt))
        total = signal[self._total].sum(axis=1)
        safe = np.where(total > 0, total, np.inf)
        sensor = signal[self._sensor]
        pr = sensor / safe
        var_total = variance[self._total].sum(axis=1)
        inside = self._sensor == self._total[:, 0]
        # PR = s / (s + o): dPR/ds = o / T^2, dPR/do = -s / T^2. Otherwise
        # (phi: B2 over C1 + C2) dPR/ds = 1 / T, dPR/dt_j = -PR / T.
        other = total - sensor
        var_in = (other ** 2 * variance[self._sensor]
                  + sensor ** 2 * (var_total - variance[self._sensor])) / safe ** 4
        var_out = (variance[self._sensor] + pr ** 2 * var_total) / safe ** 2
        return np.sqrt(np.where(inside, var_in, var_out))
