r"""Matrix-vector products read from the chip's own detectors and receivers.

Everything here works on what the orchestrator measures (dark-subtracted
photocurrents, receiver diode currents, section PRs), never on ground truth:

- the paper's input generator: which ``(PR(A), slope)`` of heater psi makes
  a vector ``[E1, E2 e^{-j chi_A}]`` (chi_A is 0 on the +1 slope, pi on -1);
- output vectors: power ratios from the output detectors, relative phases
  ``chi_m = arg y_m - arg y_{m+1}`` from the coherent receivers (Eq. 4) minus
  their calibrated offsets;
- the receivers' calibration (Supplement 1): read them on a state whose
  ``chi`` is known, the offset is the circular mean of the difference;
- a matrix estimate from the sections' measured PRs and slopes: each
  section's phase is solved from its PR given the light the calibration
  vector brings it through the already solved upstream sections (ideal
  couplers assumed), which gives the fidelity the chip itself reports;
- the output phase screen: a screen section locks the receiver ratio
  ``g+ / (g+ + g-) = 1/2 + A sin(raw chi)`` (``A`` from the two outputs'
  powers), so a wanted raw receiver phase is a ``(PR, slope)`` like any
  other section's target.

Output phase reference of a mesh chip: its receivers sit behind the screen,
so a reading is ``chi_m + (delta_m - delta_{m+1}) + hybrid offset``, and
neither the screen heaters' offsets nor the hybrids' are observable from
the chip. The receivers are calibrated with the screen heaters off, on the
locked mesh whose ``chi`` before the screen is known from its model (the
mesh analogue of Supplement 1); the offset then holds the hybrid's phase
and the screen's phase at zero drive, which defines the chip's output
reference. Programming the screen sets every relative output phase of U
against that reference: the chip implements ``D_0 U`` with ``D_0`` the
(unobservable, fixed) screen phases at zero drive.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Mapping

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .correction import PassiveModel
from .mesh import MeshLayout, MeshPhases, mesh_unitary, propagate
from .metrics import MvmErrors, mvm_errors, wrap_phase
from .mzi import section_response
from .validation import unit_vector

ComplexArray = NDArray[np.complex128]
FloatArray = NDArray[np.float64]

# The paper's calibration vector: PR(A) = 50 % on the +1 slope (Sec. 4.3).
PAPER_CALIBRATION = (0.5, 1)
# The nine input vectors of the paper's MVM experiment (Sec. 4.3, Fig. 8):
# the calibration vector, then PR(A) 20/40/60/80 % with chi_A = 0 and pi.
PAPER_MVM_INPUTS = (PAPER_CALIBRATION,) + tuple(
    (pr, slope) for slope in (1, -1) for pr in (0.2, 0.4, 0.6, 0.8))


def generator_vector(pr_a: float, slope: int) -> ComplexArray:
    """Input vector the psi generator makes when locked to ``pr_a`` on ``slope``."""
    if not 0.0 <= pr_a <= 1.0:
        raise ValueError(f'PR(A) must lie in [0, 1], got {pr_a}')
    if slope not in (1, -1):
        raise ValueError(f'slope must be +1 or -1, got {slope}')
    sign = 1.0 if slope == 1 else -1.0
    return np.array([np.sqrt(pr_a), sign * np.sqrt(1.0 - pr_a)], dtype=complex)


def generator_setting(vector: ArrayLike, atol: float = 1e-6) -> tuple[float, int]:
    """``(PR(A), slope)`` for heater psi that makes ``vector``; ValueError if it cannot.

    The generator is one balanced MZI: it makes real vectors with a relative
    phase of 0 or pi only (paper Sec. 3), up to a common phase.
    """
    v = unit_vector(vector, 2, 'input vector')
    pr_a = float(np.abs(v[0]) ** 2)
    if min(abs(v[0]), abs(v[1])) < atol:
        return pr_a, 1
    chi = float(wrap_phase(np.angle(v[0]) - np.angle(v[1])))
    if abs(chi) < atol:
        return pr_a, 1
    if abs(abs(chi) - np.pi) < atol:
        return pr_a, -1
    raise ValueError(f'the paper chip generates relative input phases of 0 or pi only, '
                     f'got {chi:.6f} rad')


def random_inputs(count: int, n_modes: int, rng: np.random.Generator) -> ComplexArray:
    """Return ``count`` random input vectors (rows) of unit norm: complex Gaussian directions."""
    vectors = rng.standard_normal((count, n_modes)) + 1j * rng.standard_normal((count, n_modes))
    return np.array([v / np.linalg.norm(v) for v in vectors])


def expected_output(unitary: ArrayLike, vector: ArrayLike) -> ComplexArray:
    """``U x`` for a unit-norm ``x``."""
    u = np.asarray(unitary, dtype=complex)
    return u @ unit_vector(vector, u.shape[0], 'input vector')


def relative_phases(vector: ArrayLike) -> FloatArray:
    """``chi_m = arg y_m - arg y_{m+1}`` of adjacent outputs, wrapped to (-pi, pi]."""
    y = np.asarray(vector, dtype=complex)
    return wrap_phase(np.angle(y[:-1]) - np.angle(y[1:]))


def power_ratios(powers: ArrayLike) -> FloatArray:
    """Output power ratios ``P_m / sum P``; ValueError if no light is measured."""
    p = np.clip(np.asarray(powers, dtype=float), 0.0, None)
    total = float(p.sum())
    if not total > 0.0:
        raise ValueError('no light on the output detectors (is the laser on?)')
    return p / total


def circular_mean(phases: ArrayLike, axis: int = 0) -> FloatArray:
    """Mean direction of phases (rad), wrapped to (-pi, pi]."""
    return wrap_phase(np.angle(np.mean(np.exp(1j * np.asarray(phases, dtype=float)),
                                       axis=axis)))


def receiver_offsets(measured_chi: ArrayLike, known_chi: ArrayLike) -> FloatArray:
    """Calibration offsets: circular mean of measured minus known (one row per reading)."""
    measured = np.atleast_2d(np.asarray(measured_chi, dtype=float))
    return circular_mean(measured - np.asarray(known_chi, dtype=float)[None, :], axis=0)


def output_vector(ratios: ArrayLike, chi: ArrayLike, reference: ArrayLike | None = None
                  ) -> ComplexArray:
    """Unit-norm output vector from power ratios and adjacent relative phases.

    The common phase is not measurable; it is taken from ``reference`` (the
    expected output) by matching the phase of the largest output.
    """
    amplitude = np.sqrt(np.clip(np.asarray(ratios, dtype=float), 0.0, None))
    chi = np.asarray(chi, dtype=float)
    phase = np.concatenate([[0.0], -np.cumsum(chi)])
    y = amplitude * np.exp(1j * phase)
    if reference is not None:
        ref = np.asarray(reference, dtype=complex)
        k = int(np.argmax(np.abs(ref)))
        y = y * np.exp(1j * (np.angle(ref[k]) - phase[k]))
    return y


def receiver_amplitudes(powers: ArrayLike) -> FloatArray:
    """Amplitude ``A_m = sqrt(P_m P_{m+1}) / (P_m + P_{m+1})`` of each receiver's ratio."""
    p = np.clip(np.asarray(powers, dtype=float), 0.0, None)
    total = p[:-1] + p[1:]
    return np.sqrt(p[:-1] * p[1:]) / np.where(total > 0, total, 1.0)


def screen_setpoints(raw_chi: ArrayLike, amplitudes: ArrayLike
                     ) -> list[tuple[float, int]]:
    """``(PR, slope)`` of each screen section for wanted raw receiver phases (rad).

    ``PR = 1/2 + A sin(chi)``; heater ``out_r<m+1>_delta`` raises ``chi_m``,
    so ``dPR/dP`` has the sign of ``cos(chi)``, which picks ``chi`` out of
    the two phases with that PR.
    """
    chi = np.asarray(raw_chi, dtype=float)
    amplitude = np.asarray(amplitudes, dtype=float)
    if chi.shape != amplitude.shape:
        raise ValueError(f'{chi.size} phases but {amplitude.size} amplitudes')
    prs = np.clip(0.5 + amplitude * np.sin(chi), 0.0, 1.0)
    return [(float(pr), 1 if np.cos(c) >= 0 else -1) for pr, c in zip(prs, chi)]


def flat_input(matrix: ArrayLike, chi: ArrayLike) -> ComplexArray:
    """Return the unit input whose output through ``matrix`` is flat with phases ``chi``.

    Flat: every output has the same amplitude, so every receiver sees two
    equally bright outputs, its ratio swings fully (``A = 1/2``) and no
    output's phase rests on a faint field.
    """
    m = np.asarray(matrix, dtype=complex)
    phase = np.concatenate([[0.0], -np.cumsum(np.asarray(chi, dtype=float))])
    if phase.size != m.shape[0]:
        raise ValueError(f'{m.shape[0]} outputs need {m.shape[0] - 1} relative phases, '
                         f'got {phase.size - 1}')
    x = np.linalg.solve(m, np.exp(1j * phase))
    return x / np.linalg.norm(x)


def phase_bias(unitary: ArrayLike, measured: ArrayLike, applied: ArrayLike,
               chi: ArrayLike) -> FloatArray:
    """Each receiver's mean phase error of a measured matrix: what the screen should remove.

    ``measured`` is the verify step's matrix (output phases unknown),
    ``applied`` its ``(K, N)`` probes and ``chi`` ``(K, N - 1)`` their
    calibrated receiver phases. The probes give ``measured`` its output
    phases (a circular mean per receiver, each probe weighted by
    ``|y_m y_{m+1}|``: a faint pair's phase is mostly noise); then the
    row phases that best align it with ``unitary`` give, per receiver, the
    error every input sees on average (a random input's error also holds
    its own share of the matrix's error, which probes would average only
    slowly).
    """
    m = np.asarray(measured, dtype=complex)
    y = np.asarray(applied, dtype=complex) @ m.T
    error = np.asarray(chi, dtype=float) - relative_phases(y.T).T
    weight = np.abs(y[:, :-1] * y[:, 1:])
    offset = np.angle(np.sum(weight * np.exp(1j * error), axis=0))
    phased = np.exp(-1j * np.concatenate([[0.0], np.cumsum(offset)]))[:, None] * m
    rows = np.angle(np.sum(phased * np.asarray(unitary, dtype=complex).conj(), axis=1))
    return wrap_phase(rows[:-1] - rows[1:])


def with_output_phases(mesh: ArrayLike, vector: ArrayLike, chi: ArrayLike) -> ComplexArray:
    """``D mesh`` with the screen ``D`` that gives ``mesh @ vector`` the relative phases ``chi``.

    Output 0 keeps its phase (the common phase is not measurable).
    """
    m = np.asarray(mesh, dtype=complex)
    before = relative_phases(m @ unit_vector(vector, m.shape[0], 'vector'))
    delta = np.concatenate([[0.0], np.cumsum(np.asarray(chi, dtype=float) - before)])
    return np.exp(-1j * delta)[:, None] * m


@dataclass(frozen=True)
class ProductResult:
    """One measured matrix-vector product against ``U x``."""

    applied: ComplexArray
    expected: ComplexArray
    measured: ComplexArray
    measured_ratios: FloatArray
    measured_chi: FloatArray
    errors: MvmErrors

    @property
    def expected_ratios(self) -> FloatArray:
        """Power ratios of ``U x``."""
        return np.abs(self.expected) ** 2

    @property
    def expected_chi(self) -> FloatArray:
        """Relative phases of ``U x``."""
        return relative_phases(self.expected)


def product_result(unitary: ArrayLike, applied: ArrayLike, ratios: ArrayLike,
                   chi: ArrayLike) -> ProductResult:
    """Compare measured ratios and calibrated phases with ``U x``."""
    expected = expected_output(unitary, applied)
    ratios = np.asarray(ratios, dtype=float)
    chi = np.asarray(chi, dtype=float)
    x = np.asarray(applied, dtype=complex)
    return ProductResult(
        applied=x / np.linalg.norm(x), expected=expected,
        measured=output_vector(ratios, chi, expected), measured_ratios=ratios,
        measured_chi=chi, errors=mvm_errors(expected, ratios[None, :], chi[None, :]))


def combined_errors(results: list[ProductResult]) -> MvmErrors:
    """Errors of a set of products pooled, for Eq. 5 bits over all of them."""
    return MvmErrors(np.concatenate([r.errors.power_errors for r in results]),
                     np.concatenate([r.errors.phase_errors for r in results]))


def _solve_phase(pr_at: Callable[[float], float], measured: float, slope: int) -> float:
    # PR(x) = 1/2 + a cos x + b sin x = 1/2 + R sin(x + c) for both sections.
    a = pr_at(0.0) - 0.5
    b = pr_at(np.pi / 2) - 0.5
    radius = float(np.hypot(a, b))
    if radius < 1e-12:
        return 0.0
    c = float(np.arctan2(a, b))
    s = float(np.arcsin(np.clip((measured - 0.5) / radius, -1.0, 1.0)))
    angle = s if slope > 0 else np.pi - s
    return float(np.mod(angle - c, 2 * np.pi))


def phases_from_prs(layout: MeshLayout, calibration_vector: ArrayLike,
                    prs: Mapping[str, float], slopes: Mapping[str, int]) -> MeshPhases:
    """Solve every section's phase from its measured PR and slope (ideal couplers).

    Sites are solved in light order, each from the fields the calibration
    vector brings it through the sites solved before it; output phases are
    left at zero (the mesh's sections do not set them).
    """
    x = unit_vector(calibration_vector, layout.n_modes, 'calibration vector')
    n_sites = len(layout.sites)
    theta = np.zeros(n_sites)
    phi = np.zeros(n_sites)
    fields = x.copy()
    for group in layout.column_groups:
        for index in group:
            site = layout.sites[index]
            name = site.name
            a1, a2 = fields[site.row], fields[site.row + 1]
            phi[index] = _solve_phase(
                lambda p: float(section_response(a1, a2, 0.0, p).pr_b),
                prs[f'{name}_phi'], slopes[f'{name}_phi'])
            theta[index] = _solve_phase(
                lambda t: float(section_response(a1, a2, t, phi[index]).pr_c),
                prs[f'{name}_theta'], slopes[f'{name}_theta'])
            out = section_response(a1, a2, theta[index], phi[index]).fields
            fields[site.row], fields[site.row + 1] = complex(out.c1), complex(out.c2)
    return MeshPhases(layout, theta, phi, np.zeros(layout.n_modes))


def estimated_unitary(layout: MeshLayout, calibration_vector: ArrayLike,
                      prs: Mapping[str, float], slopes: Mapping[str, int]) -> ComplexArray:
    """Return the matrix the sections' measured PRs imply (no output screen)."""
    return mesh_unitary(phases_from_prs(layout, calibration_vector, prs, slopes))


def known_receiver_chi(phases: MeshPhases, vector: ArrayLike,
                       passive: PassiveModel | None = None) -> FloatArray:
    """Relative output phases before the screen for ``vector`` through ``phases``.

    On the ideal mesh, or on ``passive`` (a characterised mesh) when the
    phases were fitted to it.
    """
    vector = unit_vector(vector, phases.layout.n_modes)
    if passive is None:
        fields = propagate(phases, vector)
    else:
        fields = propagate(phases, vector, passive.coupler_errors, passive.arm_transmission)
    return relative_phases(fields.before_screen)
