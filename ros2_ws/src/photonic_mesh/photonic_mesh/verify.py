r"""Measure the matrix a programmed mesh really implements, with the chip's own detectors.

With the mesh held, the modulators apply probe vectors ``x_k``; for each the
output detectors give ``|y_m|^2`` and each coherent receiver between outputs
``m`` and ``m + 1`` gives ``z = y_m conj(y_{m+1})`` through its four diodes,
``I = hp - hm`` and ``Q = gp - gm``. A real receiver reads
``I = a_I S + Re(c_I z)`` and ``Q = a_Q S + Re(c_Q z)`` with ``S = |y_m|^2 +
|y_{m+1}|^2``: its diodes' imbalance leaks ``S`` in, and its hybrid's phase and
quadrature error turn ``c_Q`` away from ``-j c_I``. These constants are
fitted from the probes themselves (the probes' ``z`` follow from the matrix
being measured), alternating with the matrix: the receivers calibrate
themselves on the light they verify.

From each probe's amplitudes and relative phases the output vector is known
up to one phase; ``M`` and those phases are found by alternating least
squares on ``y_k = c_k M x_k``. ``M`` is ``D U`` for an unknown diagonal of
output phases (the hybrids' and the screen's), which the fidelity with
output phases free does not see.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .metrics import fidelity_free_output_phases

ComplexArray = NDArray[np.complex128]
FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Verification:
    """The measured matrix and how it compares with the target."""

    measured: ComplexArray
    fidelity: float
    # The measured matrix normalised to ||V|| = sqrt(N), its output phases
    # aligned with the target's (the best diagonal).
    aligned: ComplexArray
    # Per element: |M| - |U| (both normalised to unit Frobenius norm / sqrt(N)),
    # and the phase error after the best output phases (rad).
    amplitude_errors: FloatArray
    phase_errors: FloatArray
    n_probes: int


def probe_vectors(n_modes: int, rng: np.random.Generator, count: int | None = None
                  ) -> ComplexArray:
    """Random unit probe vectors (complex Gaussian), shape ``(n_modes, count)``.

    By default ``max(3 N, 24)``: each receiver's six constants are fitted on
    the probes, and on a 4 x 4 chip 12 probes leave them loosely tied (a
    probe-dependent bias of up to 1.5e-3 in fidelity; 24 probes 4e-4).
    """
    k = max(3 * n_modes, 24) if count is None else count
    if k < n_modes + 1:
        raise ValueError(f'verification needs at least {n_modes + 1} probes for {n_modes} '
                         f'modes, got {k}')
    x = rng.standard_normal((n_modes, k)) + 1j * rng.standard_normal((n_modes, k))
    return x / np.linalg.norm(x, axis=0, keepdims=True)


def _outputs(powers: FloatArray, z: ComplexArray, predicted: ComplexArray | None = None
             ) -> ComplexArray:
    """Output vectors from amplitudes and ``z_m = y_m conj(y_{m+1})``, up to one phase each.

    Where an output is nearly dark its receiver's phase is noise and would
    break the chain for every output below it: there the phase step comes
    from the current estimate ``predicted`` (its ``z``), when there is one.
    """
    amplitude = np.sqrt(np.clip(powers, 0.0, None))
    step = np.angle(z)
    if predicted is not None:
        faint = np.abs(z) < 0.05 * np.sqrt(np.mean(np.abs(z) ** 2))
        step = np.where(faint, np.angle(predicted), step)
    phase = np.zeros_like(amplitude)
    phase[1:] = -np.cumsum(step, axis=0)
    return amplitude * np.exp(1j * phase)


def _fit_matrix(inputs: ComplexArray, outputs: ComplexArray, iterations: int = 50
                ) -> ComplexArray:
    """``M`` with ``outputs[:, k] = c_k M inputs[:, k]`` for unknown unit ``c_k``."""
    phases = np.ones(inputs.shape[1], dtype=complex)
    pseudo = np.linalg.pinv(inputs)
    matrix = outputs @ pseudo
    for _ in range(iterations):
        matrix = (outputs * phases.conj()) @ pseudo
        predicted = matrix @ inputs
        overlap = np.sum(outputs * predicted.conj(), axis=0)
        phases = np.exp(1j * np.angle(overlap))
    return matrix


def reconstruct(inputs: ArrayLike, powers: ArrayLike, receivers: ArrayLike,
                iterations: int = 60) -> ComplexArray:
    """Measured matrix from probe inputs and readings.

    ``inputs`` ``(n, K)`` are the applied probes, ``powers`` ``(n, K)`` the
    output detectors' dark-subtracted currents, ``receivers`` ``(n - 1, 4, K)``
    each receiver's ``gp, gm, hp, hm`` currents, dark subtracted.
    """
    x = np.asarray(inputs, dtype=complex)
    p = np.asarray(powers, dtype=float)
    rx = np.asarray(receivers, dtype=float)
    i_read = rx[:, 2] - rx[:, 3]
    q_read = rx[:, 0] - rx[:, 1]
    # Scale the receivers' readings to the output detectors' units (a common
    # factor per receiver, which the fitted c absorbs).
    total = p[:-1] + p[1:]
    # Start from an ideal receiver: I = Re z, Q = Im z (per unit of its scale).
    c_i = np.ones(len(rx), dtype=complex)
    c_q = np.full(len(rx), -1j)
    a_i = np.zeros(len(rx))
    a_q = np.zeros(len(rx))
    scale = np.sqrt(np.mean(i_read ** 2 + q_read ** 2, axis=1)
                    / np.maximum(np.mean(p[:-1] * p[1:], axis=1), 1e-300))
    i_n, q_n = i_read / scale[:, None], q_read / scale[:, None]
    matrix = np.zeros((p.shape[0], x.shape[0]), dtype=complex)
    z = None
    for _ in range(iterations):
        # Invert each receiver's 2x2 map: [I - a_I S, Q - a_Q S] = A [Re z, Im z].
        det = (c_i.real * -c_q.imag) - (-c_i.imag * c_q.real)
        det = np.where(np.abs(det) > 1e-12, det, 1e-12)
        ri = i_n - a_i[:, None] * total
        rq = q_n - a_q[:, None] * total
        re = (-c_q.imag[:, None] * ri + c_i.imag[:, None] * rq) / det[:, None]
        im = (-c_q.real[:, None] * ri + c_i.real[:, None] * rq) / det[:, None]
        matrix = _fit_matrix(x, _outputs(p, re + 1j * im, z))
        predicted = matrix @ x
        z = predicted[:-1] * predicted[1:].conj()
        # Refit each receiver on the predicted z: I = a S + Re(c) Re z - Im(c) Im z.
        for m in range(len(rx)):
            design = np.stack([total[m], z[m].real, -z[m].imag], axis=1)
            coef_i = np.linalg.lstsq(design, i_n[m], rcond=None)[0]
            coef_q = np.linalg.lstsq(design, q_n[m], rcond=None)[0]
            a_i[m], c_i[m] = coef_i[0], coef_i[1] + 1j * coef_i[2]
            a_q[m], c_q[m] = coef_q[0], coef_q[1] + 1j * coef_q[2]
    return matrix


def compare(target: ArrayLike, measured: ArrayLike, n_probes: int) -> Verification:
    """Fidelity (output phases free) and per-element errors of a measured matrix."""
    u = np.asarray(target, dtype=complex)
    m = np.asarray(measured, dtype=complex)
    n = u.shape[0]
    u_n = u / np.linalg.norm(u) * np.sqrt(n)
    m_n = m / np.linalg.norm(m) * np.sqrt(n)
    rows = np.exp(-1j * np.angle(np.sum(m_n * u_n.conj(), axis=1)))
    aligned = rows[:, None] * m_n
    return Verification(
        measured=m, fidelity=fidelity_free_output_phases(u, m), aligned=aligned,
        amplitude_errors=np.abs(aligned) - np.abs(u_n),
        phase_errors=np.angle(aligned * u_n.conj()), n_probes=n_probes)
