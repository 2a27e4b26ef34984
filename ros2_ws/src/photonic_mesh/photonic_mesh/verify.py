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

The receivers' fitted constants (``ReceiverFit``) also read later inputs'
phases straight, where Eq. 4's atan2 bends them by the quadrature error
and the imbalance (tens of mrad on the paper profile).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import least_squares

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


@dataclass(frozen=True)
class ReceiverFit:
    """Each receiver's constants, fitted on the probes: ``I = a_I S + Re(c_I z)``, same for Q.

    ``I`` and ``Q`` are in units of ``scale`` (A per unit of the output
    detectors' ``|y_m y_{m+1}|``), ``S`` the pair's output detector sum.
    """

    scale: FloatArray
    a_i: FloatArray
    a_q: FloatArray
    c_i: ComplexArray
    c_q: ComplexArray

    def _z(self, i_n: FloatArray, q_n: FloatArray, total: FloatArray) -> ComplexArray:
        """Invert each receiver's 2x2 map: ``[I - a_I S, Q - a_Q S] = A [Re z, Im z]``."""
        c_i, c_q = self.c_i, self.c_q
        shape = (-1,) + (1,) * (i_n.ndim - 1)
        det = (c_i.real * -c_q.imag) - (-c_i.imag * c_q.real)
        det = np.where(np.abs(det) > 1e-12, det, 1e-12).reshape(shape)
        ri = i_n - self.a_i.reshape(shape) * total
        rq = q_n - self.a_q.reshape(shape) * total
        re = (-c_q.imag.reshape(shape) * ri + c_i.imag.reshape(shape) * rq) / det
        im = (-c_q.real.reshape(shape) * ri + c_i.real.reshape(shape) * rq) / det
        return re + 1j * im

    def phases(self, powers: ArrayLike, receivers: ArrayLike) -> FloatArray:
        """Raw receiver phases with imbalance and quadrature error taken out.

        ``powers`` are the output detectors' dark-subtracted currents (``(n,)``
        or ``(n, K)``), ``receivers`` each receiver's ``gp, gm, hp, hm``
        (``(n - 1, 4)`` or ``(n - 1, 4, K)``). The I channel's rotation is kept,
        so an ideal receiver reads exactly what Eq. 4 gives, offset and all.
        """
        p = np.asarray(powers, dtype=float)
        rx = np.asarray(receivers, dtype=float)
        if rx.shape[0] != self.scale.size or p.shape[0] != self.scale.size + 1:
            raise ValueError(f'the fit is for {self.scale.size} receivers; got readings of '
                             f'{rx.shape[0]} receivers and {p.shape[0]} outputs')
        shape = (-1,) + (1,) * (p.ndim - 1)
        scale = self.scale.reshape(shape)
        z = self._z((rx[:, 2] - rx[:, 3]) / scale, (rx[:, 0] - rx[:, 1]) / scale,
                    p[:-1] + p[1:])
        return np.angle(z * np.exp(1j * np.angle(self.c_i)).reshape(shape))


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
    """Measured matrix from probe inputs and readings (``reconstruct_with_receivers``)."""
    return reconstruct_with_receivers(inputs, powers, receivers, iterations)[0]


def reconstruct_with_receivers(inputs: ArrayLike, powers: ArrayLike, receivers: ArrayLike,
                               iterations: int = 60) -> tuple[ComplexArray, ReceiverFit]:
    """Measured matrix from probe inputs and readings, and the receivers' fitted constants.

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
    scale = np.sqrt(np.mean(i_read ** 2 + q_read ** 2, axis=1)
                    / np.maximum(np.mean(p[:-1] * p[1:], axis=1), 1e-300))
    i_n, q_n = i_read / scale[:, None], q_read / scale[:, None]
    # Start from an ideal receiver: I = Re z, Q = Im z (per unit of its scale).
    n_rx = len(rx)
    fit = ReceiverFit(scale, np.zeros(n_rx), np.zeros(n_rx), np.ones(n_rx, dtype=complex),
                      np.full(n_rx, -1j))
    z = None
    # The alternation is not a descent (a faint pair's phase comes from the last
    # estimate): it can wander off, so the iterate that explains the readings
    # best is kept (16x16: 1.2e-3 from the truth where the 60th was 1.1e-2).
    best: tuple[float, ComplexArray] | None = None
    readings = _Readings(x, p, i_n, q_n, total)
    for _ in range(iterations):
        matrix = _fit_matrix(x, _outputs(p, fit._z(i_n, q_n, total), z))
        predicted = matrix @ x
        z = predicted[:-1] * predicted[1:].conj()
        constants, residual = readings.receivers(predicted)
        fit = _receiver_fit(scale, constants)
        cost = float(np.sum(residual ** 2))
        if best is None or cost < best[0]:
            best = cost, matrix
    if best is None:
        raise ValueError('iterations must be at least 1')
    # Then a descent on the same cost from there: on one 16x16 chip the best
    # iterate explained the readings 500 times worse than the true matrix did,
    # and measured 0.9922 against a truth of 0.9967.
    matrix = readings.descend(best[1])
    constants, _ = readings.receivers(matrix @ x)
    return matrix, _receiver_fit(scale, constants)


def _receiver_fit(scale: FloatArray, constants: ComplexArray) -> ReceiverFit:
    return ReceiverFit(scale, constants[0].real, constants[1].real, constants[2], constants[3])


class _Readings:
    """What the probes read, and how well a matrix explains it (``I, Q`` in receiver units).

    The cost is the relative misfit of every output detector and of each
    receiver's ``I`` and ``Q`` after its six constants are fitted to the
    matrix's ``z`` (they are linear in them, so only the matrix is searched).
    """

    def __init__(self, x: ComplexArray, p: FloatArray, i_n: FloatArray, q_n: FloatArray,
                 total: FloatArray) -> None:
        self.x, self.p, self.total = x, p, total
        self.iq = np.stack([i_n, q_n], axis=1)                # (n - 1, 2, K)
        self.weights = (1 / np.sqrt(np.sum(self.iq ** 2)), 1 / np.sqrt(np.sum(p ** 2)))

    def receivers(self, predicted: ComplexArray) -> tuple[ComplexArray, FloatArray]:
        """Return the receivers' constants (a_I, a_Q, c_I, c_Q) and the residuals."""
        z = predicted[:-1] * predicted[1:].conj()
        n_rx = len(z)
        constants = np.empty((4, n_rx), dtype=complex)
        misfit = np.empty_like(self.iq)
        for m in range(n_rx):
            design = np.stack([self.total[m], z[m].real, -z[m].imag], axis=1)
            coef = np.linalg.lstsq(design, self.iq[m].T, rcond=None)[0]   # (3, 2)
            misfit[m] = (design @ coef).T - self.iq[m]
            constants[:, m] = (coef[0, 0], coef[0, 1], coef[1, 0] + 1j * coef[2, 0],
                               coef[1, 1] + 1j * coef[2, 1])
        powers = np.abs(predicted) ** 2 - self.p
        residual = np.concatenate([self.weights[0] * misfit.ravel(),
                                   self.weights[1] * powers.ravel()])
        return constants, residual

    def descend(self, start: ComplexArray) -> ComplexArray:
        """Least squares on the cost from ``start`` (Jacobian with the constants held)."""
        n = start.shape[0]
        x = self.x

        def matrix(v: FloatArray) -> ComplexArray:
            return v[:n * n].reshape(n, n) + 1j * v[n * n:].reshape(n, n)

        def residual(v: FloatArray) -> FloatArray:
            return self.receivers(matrix(v) @ x)[1]

        def jacobian(v: FloatArray) -> FloatArray:
            y = matrix(v) @ x                                   # (n, K)
            constants, _ = self.receivers(y)
            k = x.shape[1]
            # d y[m, k] / d Re M[m, j] = x[j, k]; / d Im M[m, j] = 1j x[j, k].
            rx = np.zeros((n - 1, 2, k, 2, n, n))
            c = np.stack([constants[2], constants[3]], axis=1)[:, :, None, None]
            for m in range(n - 1):
                for part, unit in enumerate((1.0, 1j)):
                    upper = c[m] * (unit * x.T)[None] * y[m + 1].conj()[None, :, None]
                    lower = c[m] * y[m][None, :, None] * np.conj(unit * x.T)[None]
                    rx[m, :, :, part, m, :] = upper.real
                    rx[m, :, :, part, m + 1, :] = lower.real
            powers = np.zeros((n, k, 2, n, n))
            for m in range(n):
                w = y[m].conj()[:, None] * x.T                 # (K, n)
                powers[m, :, 0, m, :] = 2 * w.real
                powers[m, :, 1, m, :] = -2 * w.imag
            return np.concatenate([self.weights[0] * rx.reshape(-1, 2 * n * n),
                                   self.weights[1] * powers.reshape(-1, 2 * n * n)])

        start_v = np.concatenate([start.real.ravel(), start.imag.ravel()])
        # It converges in 10-20 steps (16x16: the cost from 3e-3 to 1e-6).
        found = least_squares(residual, start_v, jac=jacobian, method='lm', ftol=1e-4,
                              xtol=1e-8, max_nfev=30)
        better = float(np.sum(found.fun ** 2)) < float(np.sum(residual(start_v) ** 2))
        return matrix(found.x) if better else start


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
