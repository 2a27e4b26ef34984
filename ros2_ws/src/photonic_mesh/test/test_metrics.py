"""Figures of merit: resolution (paper Eq. 5), accuracy, precision, fidelity, MVM errors."""

from hypothesis import given, settings
from hypothesis import strategies as st
import numpy as np
from photonic_mesh.metrics import (accuracy, fidelity, fidelity_free_output_phases,
                                   mvm_errors, mvm_errors_free_output_phases, precision,
                                   resolution_bits, rms_error, wrap_phase)
from photonic_mesh.mzi import mzi_transfer, receiver_chi
import pytest
from scipy.linalg import expm
from scipy.optimize import minimize_scalar
from scipy.stats import unitary_group

seeds = st.integers(0, 2 ** 32 - 1)


def haar(n_modes: int, rng: np.random.Generator) -> np.ndarray:
    return unitary_group.rvs(n_modes, random_state=rng)


# --- resolution, accuracy, precision (Eq. 5) ---------------------------------------------

@pytest.mark.parametrize('sigma, span, bits', [
    (1.0, 1.0, 0.0),
    (0.5, 1.0, 1.0),
    (2.0 ** -10, 1.0, 10.0),
    (0.25, 2.0, 3.0),
    (2 * np.pi / 256, 2 * np.pi, 8.0),
], ids=['sigma-equals-span', 'half', '1-in-1024', 'span-2', 'phase-8-bits'])
def test_resolution_is_log2_span_over_sigma(sigma, span, bits):
    assert resolution_bits(sigma, span) == pytest.approx(bits, abs=1e-12)


@pytest.mark.parametrize('sigma, bits', [(3.7e-4, 11.4), (7.5e-5, 13.7), (7.75e-3, 7.01)],
                         ids=['accuracy-11.4', 'precision-13.7', 'mvm-power-7.01'])
def test_resolution_reproduces_the_paper_figures(sigma, bits):
    """DESIGN.md: 11.4 bits is a mean deviation of about 0.037 % of the PR span."""
    assert resolution_bits(sigma) == pytest.approx(bits, abs=0.01)


def test_resolution_of_the_paper_phase_figure():
    """8.04 bits of phase over 2 pi is 23.9 mrad (paper Sec. 4.3)."""
    assert resolution_bits(23.9e-3, 2 * np.pi) == pytest.approx(8.04, abs=0.01)


def test_resolution_of_zero_sigma_is_infinite():
    assert resolution_bits(0.0) == float('inf')


@pytest.mark.parametrize('sigma', [-1e-3, -1.0, float('nan'), float('inf')],
                         ids=['small-negative', 'negative', 'nan', 'inf'])
def test_resolution_rejects_invalid_sigma(sigma):
    with pytest.raises(ValueError, match='sigma must be a finite non-negative number'):
        resolution_bits(sigma)


@pytest.mark.parametrize('span', [0.0, -1.0], ids=['zero-span', 'negative-span'])
def test_resolution_rejects_a_non_positive_span(span):
    with pytest.raises(ValueError):
        resolution_bits(1e-3, span)


def test_accuracy_precision_rms_on_known_arrays():
    measured = np.array([0.21, 0.19, 0.23, 0.17])
    assert accuracy(measured, 0.2) == pytest.approx(0.02, abs=1e-15)
    assert rms_error(measured, 0.2) == pytest.approx(np.sqrt((1 + 1 + 9 + 9) / 4) * 1e-2,
                                                     abs=1e-15)
    target = np.array([0.2, 0.2, 0.2, 0.1])
    assert accuracy(measured, target) == pytest.approx((0.01 + 0.01 + 0.03 + 0.07) / 4)
    # A constant offset: accuracy and RMS both equal it, precision is blind to it.
    offset = np.full(5, 0.5) + 4e-4
    assert accuracy(offset, 0.5) == pytest.approx(4e-4, rel=1e-9)
    assert rms_error(offset, 0.5) == pytest.approx(4e-4, rel=1e-9)
    assert precision(offset) == pytest.approx(0.0, abs=1e-15)


def test_precision_is_the_population_standard_deviation():
    """Paper: ``sigma_prec = sqrt(<(PR - PR_mean)^2>)``, i.e. divided by n, not n - 1."""
    readings = [1.0, 2.0, 3.0, 4.0]
    assert precision(readings) == pytest.approx(np.sqrt(1.25), abs=1e-15)


def test_rms_is_at_least_accuracy(rng):
    errors = rng.normal(0, 1e-3, 500)
    assert rms_error(errors, 0.0) >= accuracy(errors, 0.0)
    # For Gaussian errors mean |e| / rms = sqrt(2/pi).
    assert accuracy(errors, 0.0) / rms_error(errors, 0.0) == pytest.approx(
        np.sqrt(2 / np.pi), rel=0.05)


# --- fidelity ------------------------------------------------------------------------------

@settings(max_examples=30, deadline=None)
@given(seed=seeds, n_modes=st.integers(2, 6), global_phase=st.floats(-10, 10))
def test_fidelity_is_one_up_to_a_global_phase(seed, n_modes, global_phase):
    unitary = haar(n_modes, np.random.default_rng(seed))
    assert fidelity(unitary, unitary) == pytest.approx(1.0, abs=1e-12)
    rotated = np.exp(1j * global_phase) * unitary
    assert fidelity(unitary, rotated) == pytest.approx(1.0, abs=1e-12)


@settings(max_examples=30, deadline=None)
@given(seed=seeds, n_modes=st.integers(2, 6))
def test_fidelity_is_below_one_for_different_matrices_and_invariant(seed, n_modes):
    rng = np.random.default_rng(seed)
    target, actual, left, right = (haar(n_modes, rng) for _ in range(4))
    value = fidelity(target, actual)
    assert 0.0 <= value < 1.0 - 1e-9
    # Symmetric, and unchanged by a common change of basis on either side.
    assert fidelity(actual, target) == pytest.approx(value, abs=1e-12)
    changed = fidelity(left @ target @ right, left @ actual @ right)
    assert changed == pytest.approx(value, abs=1e-12)


def test_fidelity_of_orthogonal_matrices_is_zero():
    """``Tr(I^H X) = 0`` for the swap: nothing in common."""
    assert fidelity(np.eye(2), [[0, 1], [1, 0]]) == pytest.approx(0.0, abs=1e-15)


def test_fidelity_of_a_small_phase_error():
    """``V = U diag(e^{j e}, 1)``: ``|1 + e^{j e}|^2 / 4 = cos^2(e/2)``."""
    unitary = mzi_transfer(0.7, 2.1)
    error = 0.05
    actual = unitary @ np.diag([np.exp(1j * error), 1.0])
    assert fidelity(unitary, actual) == pytest.approx(np.cos(error / 2) ** 2, abs=1e-12)


@settings(max_examples=30, deadline=None)
@given(seed=seeds, n_modes=st.integers(2, 8),
       phases=st.lists(st.floats(-10, 10), min_size=8, max_size=8))
def test_free_output_phases_fidelity_is_one_for_any_output_screen(seed, n_modes, phases):
    unitary = haar(n_modes, np.random.default_rng(seed))
    screen = np.diag(np.exp(1j * np.array(phases[:n_modes])))
    free = fidelity_free_output_phases(unitary, screen @ unitary)
    assert free == pytest.approx(1.0, abs=1e-12)


@settings(max_examples=30, deadline=None)
@given(seed=seeds, n_modes=st.integers(2, 6))
def test_free_output_phases_fidelity_is_at_least_the_fidelity(seed, n_modes):
    rng = np.random.default_rng(seed)
    target, actual = haar(n_modes, rng), haar(n_modes, rng)
    free = fidelity_free_output_phases(target, actual)
    assert fidelity(target, actual) <= free + 1e-12
    assert free <= 1.0 + 1e-12


@pytest.mark.parametrize('n_modes', [2, 3, 6], ids=['N2', 'N3', 'N6'])
def test_output_phases_cannot_fix_an_input_phase_error(n_modes, rng):
    target = haar(n_modes, rng)
    input_error = np.ones(n_modes, dtype=complex)
    input_error[0] = np.exp(0.3j)
    actual = target @ np.diag(input_error)
    assert fidelity_free_output_phases(target, actual) < 1.0 - 1e-4
    # Nor a mixing error: a swap of two outputs is worse than any phase screen.
    swapped = np.eye(n_modes)[[1, 0] + list(range(2, n_modes))] @ target
    assert fidelity_free_output_phases(target, swapped) < 1.0 - 1e-3


def test_free_output_phases_fidelity_equals_brute_force_maximum_for_2x2(rng):
    """Maximise ``|Tr(U^H diag(1, e^{j d}) V)|^2 / 4`` over ``d`` numerically."""
    for _ in range(5):
        target, actual = haar(2, rng), haar(2, rng)

        def negative(d, target=target, actual=actual):
            screen = np.diag([1.0, np.exp(1j * d)])
            return -abs(np.trace(target.conj().T @ screen @ actual)) ** 2 / 4

        grid = np.linspace(-np.pi, np.pi, 721)
        start = grid[np.argmin([negative(d) for d in grid])]
        best = minimize_scalar(negative, bounds=(start - 0.01, start + 0.01), method='bounded',
                               options={'xatol': 1e-12})
        free = fidelity_free_output_phases(target, actual)
        assert free == pytest.approx(-best.fun, abs=1e-10)


@pytest.mark.parametrize('function', [fidelity, fidelity_free_output_phases],
                         ids=['fidelity', 'free-output-phases'])
def test_fidelity_rejects_mismatched_or_bad_matrices(function):
    with pytest.raises(ValueError, match='differ in size'):
        function(np.eye(2), np.eye(3))
    with pytest.raises(ValueError, match='square'):
        function(np.eye(2), np.ones((2, 3)))
    with pytest.raises(ValueError, match='NaN or infinite'):
        function(np.eye(2), [[np.nan, 0], [0, 1]])


# --- phase wrapping and MVM errors -----------------------------------------------------------

@pytest.mark.parametrize('phase, wrapped', [
    (2 * np.pi - 0.01, -0.01),
    (-2 * np.pi + 0.01, 0.01),
    (0.3 + 6 * np.pi, 0.3),
    (np.pi, np.pi),
    (3 * np.pi, np.pi),
    (0.0, 0.0),
], ids=['just-under-2pi', 'just-over-minus-2pi', 'three-turns', 'pi', '3pi', 'zero'])
def test_wrap_phase(phase, wrapped):
    assert wrap_phase(phase) == pytest.approx(wrapped, abs=1e-12)


def test_wrap_phase_maps_minus_pi_into_the_documented_half_open_interval():
    assert wrap_phase(-np.pi) == pytest.approx(np.pi, abs=1e-12)


def _expected_outputs(rng, n_vectors=9, n_modes=2):
    unitary = mzi_transfer(0.15 * np.pi, 1.8 * np.pi) if n_modes == 2 else haar(n_modes, rng)
    inputs = rng.standard_normal((n_modes, n_vectors)) + 1j * rng.standard_normal(
        (n_modes, n_vectors))
    return (unitary @ inputs).T


def _exact_readings(outputs):
    ratios = np.abs(outputs) ** 2 / np.sum(np.abs(outputs) ** 2, axis=1, keepdims=True)
    chi = np.angle(outputs[:, :-1]) - np.angle(outputs[:, 1:])
    return ratios, chi


@pytest.mark.parametrize('n_modes', [2, 4], ids=['2x2', '4x4'])
def test_mvm_errors_vanish_for_exact_measurements(n_modes, rng):
    outputs = _expected_outputs(rng, n_modes=n_modes)
    ratios, chi = _exact_readings(outputs)
    errors = mvm_errors(outputs, ratios, chi)
    assert errors.power_errors.shape == (9 * n_modes,)
    assert errors.phase_errors.shape == (9 * (n_modes - 1),)
    assert np.max(np.abs(errors.power_errors)) < 1e-14
    assert np.max(np.abs(errors.phase_errors)) < 1e-12
    # Expected outputs scaled by any power and global phase are the same outputs.
    scaled = mvm_errors(0.01 * np.exp(0.7j) * outputs, ratios, chi)
    assert np.max(np.abs(scaled.power_errors)) < 1e-14
    assert np.max(np.abs(scaled.phase_errors)) < 1e-12


def test_mvm_phase_convention_matches_the_coherent_receiver(rng):
    """``chi = arg(y_m) - arg(y_m+1)``, as an ideal receiver on outputs m, m+1 reads it."""
    outputs = _expected_outputs(rng)
    e1, e2 = outputs[:, 0], outputs[:, 1]
    chi = receiver_chi(np.abs(e1 + 1j * e2) ** 2 / 4, np.abs(e1 - 1j * e2) ** 2 / 4,
                       np.abs(e1 + e2) ** 2 / 4, np.abs(e1 - e2) ** 2 / 4)
    ratios, _ = _exact_readings(outputs)
    errors = mvm_errors(outputs, ratios, chi[:, None])
    assert np.max(np.abs(errors.phase_errors)) < 1e-12
    flipped = mvm_errors(outputs, ratios, -chi[:, None])
    assert np.max(np.abs(flipped.phase_errors)) > 0.1


def test_mvm_errors_for_known_offsets(rng):
    outputs = _expected_outputs(rng)
    ratios, chi = _exact_readings(outputs)
    power_offset = np.array([7.75e-3, -7.75e-3])  # power ratios still sum to 1
    phase_offset = 23.9e-3
    errors = mvm_errors(outputs, ratios + power_offset, chi + phase_offset)
    np.testing.assert_allclose(errors.power_errors, np.tile(power_offset, 9), atol=1e-14)
    np.testing.assert_allclose(errors.phase_errors, phase_offset, atol=1e-12)
    assert errors.power_rmse == pytest.approx(7.75e-3, rel=1e-9)
    assert errors.phase_rmse == pytest.approx(phase_offset, rel=1e-9)
    # The paper's MVM figures (Sec. 4.3): 7.01 bits power, 8.04 bits phase.
    assert errors.power_bits == pytest.approx(7.01, abs=0.01)
    assert errors.phase_bits == pytest.approx(8.04, abs=0.01)
    exact = mvm_errors(outputs, ratios, chi)
    assert exact.power_bits == float('inf') or exact.power_bits > 40


def test_mvm_phase_errors_wrap(rng):
    """A phase error of ``2 pi - 0.01`` counts as ``-0.01``."""
    outputs = _expected_outputs(rng)
    ratios, chi = _exact_readings(outputs)
    errors = mvm_errors(outputs, ratios, chi + 2 * np.pi - 0.01)
    np.testing.assert_allclose(errors.phase_errors, -0.01, atol=1e-12)
    assert errors.phase_rmse == pytest.approx(0.01, rel=1e-9)
    assert errors.phase_bits == pytest.approx(np.log2(2 * np.pi / 0.01), rel=1e-9)
    # Readings offset by whole turns are exact.
    turns = mvm_errors(outputs, ratios, chi - 4 * np.pi)
    assert np.max(np.abs(turns.phase_errors)) < 1e-12


def test_mvm_errors_accept_a_single_vector():
    output = mzi_transfer(0.15 * np.pi, 1.8 * np.pi) @ (np.array([1, 1]) / np.sqrt(2))
    errors = mvm_errors(output, [0.6836 + 1e-3, 1 - 0.6836 - 1e-3], [0.218 * np.pi])
    np.testing.assert_allclose(errors.power_errors, [1e-3, -1e-3], atol=1e-4)
    assert abs(errors.phase_errors[0]) < 1e-3


def test_products_with_free_output_phases_ignore_them_and_see_the_rest():
    rng = np.random.default_rng(31)
    target = unitary_group.rvs(6, random_state=31)
    inputs = rng.normal(size=(8, 6)) + 1j * rng.normal(size=(8, 6))
    screen = np.diag(np.exp(1j * rng.uniform(-np.pi, np.pi, 6)))
    exact = mvm_errors_free_output_phases(target, screen @ target, inputs)
    assert np.max(np.abs(exact.power_errors)) < 1e-12
    assert np.max(np.abs(exact.phase_errors)) < 1e-12
    # A small error of the mesh itself is seen, whatever the output phases.
    off = expm(1j * 1e-2 * _hermitian(rng, 6)) @ target
    seen = mvm_errors_free_output_phases(target, screen @ off, inputs)
    assert seen.power_bits == pytest.approx(mvm_errors_free_output_phases(
        target, off, inputs).power_bits)
    assert 4 < seen.phase_bits < 12 and 4 < seen.power_bits < 14


def _hermitian(rng, n):
    a = rng.normal(size=(n, n)) + 1j * rng.normal(size=(n, n))
    return (a + a.conj().T) / 2
