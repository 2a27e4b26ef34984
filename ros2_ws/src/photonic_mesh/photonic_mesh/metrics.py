"""Figures of merit: accuracy, precision and resolution (paper Eq. 5), fidelity, MVM errors."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .validation import check_matrix


def resolution_bits(sigma: float, span: float = 1.0) -> float:
    r"""Paper Eq. 5: ``log2((PR_max - PR_min) / sigma)``; ``inf`` for ``sigma = 0``."""
    if sigma < 0 or not np.isfinite(sigma):
        raise ValueError(f'sigma must be a finite non-negative number, got {sigma!r}')
    if not span > 0 or not np.isfinite(span):
        raise ValueError(f'span must be a finite positive number, got {span!r}')
    return float('inf') if sigma == 0 else float(np.log2(span / sigma))


def accuracy(measured: ArrayLike, target: ArrayLike) -> float:
    """Mean absolute deviation from the target (the paper's sigma_acc)."""
    return float(np.mean(np.abs(np.asarray(measured) - np.asarray(target))))


def precision(readings: ArrayLike) -> float:
    """Return the std of repeated readings at one target (the paper's sigma_prec)."""
    return float(np.std(np.asarray(readings, dtype=float)))


def rms_error(measured: ArrayLike, target: ArrayLike) -> float:
    """Root-mean-square deviation from the target."""
    return float(np.sqrt(np.mean((np.asarray(measured) - np.asarray(target)) ** 2)))


def _pair(target: ArrayLike, actual: ArrayLike) -> tuple[NDArray[np.complex128],
                                                         NDArray[np.complex128], float]:
    u = check_matrix(target, 'target matrix')
    v = check_matrix(actual, 'actual matrix')
    if u.shape != v.shape:
        raise ValueError(f'matrices differ in size: {u.shape} and {v.shape}')
    norm = float(np.sum(np.abs(u) ** 2) * np.sum(np.abs(v) ** 2))
    if norm == 0:
        raise ValueError('a matrix of zeros has no fidelity')
    return u, v, norm


def fidelity(target: ArrayLike, actual: ArrayLike) -> float:
    r"""``|Tr(U^H V)|^2 / (||U||_F^2 ||V||_F^2)``: 1 for equal matrices up to a factor.

    For unitary ``U`` and ``V`` this is DESIGN.md's ``|Tr(U^H V)|^2 / N^2``;
    the norms take out a loss that is the same on every path (a lossy chip's
    matrix is ``t U``), which no programming can change.
    """
    u, v, norm = _pair(target, actual)
    return float(abs(np.trace(u.conj().T @ v)) ** 2 / norm)


def fidelity_free_output_phases(target: ArrayLike, actual: ArrayLike) -> float:
    r"""Fidelity maximised over a diagonal of output phases ``D``.

    ``Tr(U^H D V) = sum_m D_mm (V U^H)_mm``, so the maximum is
    ``(sum_m |(V U^H)_mm|)^2``, normalised as ``fidelity``.
    """
    u, v, norm = _pair(target, actual)
    return float(np.sum(np.abs(np.diag(v @ u.conj().T))) ** 2 / norm)


def wrap_phase(phase: ArrayLike) -> NDArray[np.float64]:
    """Wrap phases to ``(-pi, pi]``."""
    return np.pi - np.mod(np.pi - np.asarray(phase, dtype=float), 2 * np.pi)


@dataclass(frozen=True)
class MvmErrors:
    """Errors of matrix-vector products against their expected outputs."""

    power_errors: NDArray[np.float64]
    phase_errors: NDArray[np.float64]

    @property
    def power_rmse(self) -> float:
        """RMS error of the output power ratios."""
        return float(np.sqrt(np.mean(self.power_errors ** 2)))

    @property
    def phase_rmse(self) -> float:
        """RMS error of the relative output phases (rad)."""
        return float(np.sqrt(np.mean(self.phase_errors ** 2)))

    @property
    def power_bits(self) -> float:
        """Eq. 5 with the mean absolute power-ratio error over a span of 1."""
        return resolution_bits(float(np.mean(np.abs(self.power_errors))), 1.0)

    @property
    def phase_bits(self) -> float:
        """Eq. 5 with the mean absolute phase error over a span of 2 pi."""
        return resolution_bits(float(np.mean(np.abs(self.phase_errors))), 2 * np.pi)


def mvm_errors(expected: ArrayLike, measured_power_ratios: ArrayLike,
               measured_relative_phases: ArrayLike) -> MvmErrors:
    """Compare measured outputs with expected output vectors (one per row).

    Power ratios are ``|y_m|^2 / sum |y|^2``; relative phases are
    ``arg(y_m) - arg(y_{m+1})`` (the ``chi`` of DESIGN.md) for adjacent outputs.
    """
    y = np.atleast_2d(np.asarray(expected, dtype=complex))
    ratios = np.abs(y) ** 2 / np.sum(np.abs(y) ** 2, axis=1, keepdims=True)
    chi = np.angle(y[:, :-1]) - np.angle(y[:, 1:])
    power_errors = np.atleast_2d(measured_power_ratios) - ratios
    phase_errors = wrap_phase(np.atleast_2d(measured_relative_phases) - chi)
    return MvmErrors(power_errors.ravel(), phase_errors.ravel())


def mvm_errors_free_output_phases(target: ArrayLike, actual: ArrayLike,
                                  inputs: ArrayLike) -> MvmErrors:
    """Errors of ``actual``'s products against ``target``'s, output phases free.

    ``inputs`` holds one input vector per row. ``actual`` first gets the
    output phases that maximise the fidelity (``fidelity_free_output_phases``:
    ``D_mm = exp(-i arg (V U^H)_mm)``), as a chip whose output screen is left
    out would be read; power ratios do not depend on them, relative phases do.
    """
    u = np.asarray(target, dtype=complex)
    v = np.asarray(actual, dtype=complex)
    phased = np.exp(-1j * np.angle(np.diag(v @ u.conj().T)))[:, None] * v
    x = np.atleast_2d(np.asarray(inputs, dtype=complex))
    y = x @ phased.T
    ratios = np.abs(y) ** 2 / np.sum(np.abs(y) ** 2, axis=1, keepdims=True)
    return mvm_errors(x @ u.T, ratios, np.angle(y[:, :-1]) - np.angle(y[:, 1:]))
