r"""Physics of one MZI: paper Eqs. 1, 3, 4, 7-8 and the figures of Secs. 2 and 4.

Conventions (DESIGN.md): ``T = K diag(e^{-j theta}, 1) K diag(1, e^{-j phi})``
with ``K = [[1, -j], [-j, 1]]/sqrt(2)``; a vector is ``[E1, E2 e^{-j chi}]``,
so ``chi = arg(E1) - arg(E2)``.
"""

import warnings

from hypothesis import given, settings
from hypothesis import strategies as st
import numpy as np
from photonic_mesh.metrics import fidelity_free_output_phases, wrap_phase
from photonic_mesh.mzi import (coupler_matrix, mzi_fields, mzi_transfer, phase_detector_chi,
                               receiver_chi, section_response)
import pytest

PI = np.pi
# The paper's worked example (Secs. 2 and 4.3): target phases and calibration input.
PAPER_THETA, PAPER_PHI = 0.15 * PI, 1.8 * PI
PAPER_INPUT = np.array([1.0, 1.0]) / np.sqrt(2)
# T from Eq. 1 (DESIGN.md: the printed Eq. 6 rounds two entries differently).
PAPER_T = np.array([[-0.0545 - 0.2270j, 0.3721 - 0.8984j],
                    [-0.2270 - 0.9455j, -0.0893 + 0.2157j]])

angles = st.floats(-4 * PI, 4 * PI, allow_nan=False, allow_infinity=False)
amplitudes = st.floats(1e-3, 10.0, allow_nan=False, allow_infinity=False)


def eq1_closed_form(theta: float, phi: float) -> np.ndarray:
    """Paper Eq. 1 written out, independent of the coupler product in the module."""
    return -1j * np.exp(-1j * theta / 2) * np.array(
        [[np.sin(theta / 2), np.cos(theta / 2) * np.exp(-1j * phi)],
         [np.cos(theta / 2), -np.sin(theta / 2) * np.exp(-1j * phi)]])


def wrapped_distance(a, b) -> np.ndarray:
    """Absolute phase difference on the circle."""
    return np.abs(wrap_phase(np.asarray(a) - np.asarray(b)))


# --- transfer matrix (Eq. 1) ------------------------------------------------------

@settings(max_examples=60, deadline=None)
@given(theta=angles, phi=angles)
def test_transfer_equals_eq1_closed_form(theta, phi):
    np.testing.assert_allclose(mzi_transfer(theta, phi), eq1_closed_form(theta, phi),
                               atol=1e-12)


@settings(max_examples=60, deadline=None)
@given(theta=angles, phi=angles, error_1=st.floats(-0.3, 0.3), error_2=st.floats(-0.3, 0.3))
def test_transfer_is_unitary_also_with_splitting_errors(theta, phi, error_1, error_2):
    transfer = mzi_transfer(theta, phi, (error_1, error_2))
    np.testing.assert_allclose(transfer.conj().T @ transfer, np.eye(2), atol=1e-12)


def test_ideal_coupler_is_the_design_50_50_coupler():
    np.testing.assert_allclose(coupler_matrix(), np.array([[1, -1j], [-1j, 1]]) / np.sqrt(2),
                               atol=1e-15)


@settings(max_examples=40, deadline=None)
@given(theta=angles, phi=angles, a1_re=amplitudes, a2_im=amplitudes,
       error_1=st.floats(-0.2, 0.2), error_2=st.floats(-0.2, 0.2))
def test_fields_at_outputs_equal_transfer_times_input(theta, phi, a1_re, a2_im, error_1,
                                                      error_2):
    inputs = np.array([a1_re + 0.3j, -0.7 + 1j * a2_im])
    fields = mzi_fields(inputs[0], inputs[1], theta, phi, error_1, error_2)
    outputs = mzi_transfer(theta, phi, (error_1, error_2)) @ inputs
    np.testing.assert_allclose([fields.c1, fields.c2], outputs, atol=1e-12)
    internal = coupler_matrix(error_1) @ np.array([inputs[0], inputs[1] * np.exp(-1j * phi)])
    np.testing.assert_allclose([fields.b1, fields.b2], internal, atol=1e-12)
    # Lossless: power is conserved at every stage.
    power_in = np.sum(np.abs(inputs) ** 2)
    assert fields.total_power == pytest.approx(power_in, rel=1e-12)
    assert abs(fields.b1) ** 2 + abs(fields.b2) ** 2 == pytest.approx(power_in, rel=1e-12)


# --- the paper's worked example ------------------------------------------------------

def test_paper_gate_matrix():
    np.testing.assert_allclose(mzi_transfer(PAPER_THETA, PAPER_PHI), PAPER_T, atol=1e-4)


def test_paper_gate_power_ratios_and_slopes():
    response = section_response(PAPER_INPUT[0], PAPER_INPUT[1], PAPER_THETA, PAPER_PHI)
    assert response.pr_b == pytest.approx(0.2061, abs=1e-4)
    assert response.dpr_b_dphi > 0
    assert response.pr_c == pytest.approx(0.6836, abs=1e-4)
    assert response.dpr_c_dtheta > 0
    assert response.total_power == pytest.approx(1.0, rel=1e-12)


def test_paper_gate_output_vector():
    """``V_C = e^{-j 0.412 pi} [0.827, 0.562 e^{-j 0.218 pi}]`` (Sec. 4.3, P_T = 1)."""
    output = mzi_transfer(PAPER_THETA, PAPER_PHI) @ PAPER_INPUT
    assert np.abs(output) == pytest.approx([0.827, 0.562], abs=1e-3)
    assert np.angle(output[0]) / PI == pytest.approx(-0.412, abs=1e-3)
    chi_c = wrap_phase(np.angle(output[0]) - np.angle(output[1]))
    assert chi_c / PI == pytest.approx(0.218, abs=1e-3)
    printed = np.exp(-0.412j * PI) * np.array([0.827, 0.562 * np.exp(-0.218j * PI)])
    np.testing.assert_allclose(output, printed, atol=2e-3)


def test_paper_wrong_branch_same_pr_b_opposite_slope_other_matrix():
    """``phi = 1.2 pi`` gives the same PR(B) on the negative slope (Fig. 2b)."""
    right = section_response(PAPER_INPUT[0], PAPER_INPUT[1], PAPER_THETA, PAPER_PHI)
    wrong = section_response(PAPER_INPUT[0], PAPER_INPUT[1], PAPER_THETA, 1.2 * PI)
    assert wrong.pr_b == pytest.approx(right.pr_b, abs=1e-12)
    assert wrong.dpr_b_dphi < 0 < right.dpr_b_dphi
    assert wrong.dpr_b_dphi == pytest.approx(-right.dpr_b_dphi, abs=1e-12)
    t_right = mzi_transfer(PAPER_THETA, PAPER_PHI)
    t_wrong = mzi_transfer(PAPER_THETA, 1.2 * PI)
    assert np.max(np.abs(t_right - t_wrong)) > 0.5
    # Not even the same gate up to output phases: a distinct transfer matrix.
    assert fidelity_free_output_phases(t_right, t_wrong) < 0.9


# --- Eq. 3 and the section derivatives --------------------------------------------------

@settings(max_examples=80, deadline=None)
@given(e1=amplitudes, e2=amplitudes, chi=angles, phi=angles, theta=angles,
       common=angles)
def test_pr_b_follows_eq3(e1, e2, chi, phi, theta, common):
    """``PR(B) = 1/2 + E1 E2 sin(chi + phi)/P_T`` and its phi derivative."""
    a1 = e1 * np.exp(1j * common)
    a2 = e2 * np.exp(1j * (common - chi))
    response = section_response(a1, a2, theta, phi)
    total = e1 ** 2 + e2 ** 2
    assert response.total_power == pytest.approx(total, rel=1e-12)
    assert response.pr_b == pytest.approx(0.5 + e1 * e2 * np.sin(chi + phi) / total,
                                          abs=1e-12)
    assert response.dpr_b_dphi == pytest.approx(e1 * e2 * np.cos(chi + phi) / total,
                                                abs=1e-12)


@settings(max_examples=80, deadline=None)
@given(e1=amplitudes, e2=amplitudes, chi=angles, phi=angles, theta=angles)
def test_theta_section_is_a_sinusoid_of_amplitude_set_by_pr_b(e1, e2, chi, phi, theta):
    """``PR(C) - 1/2`` and ``dPR(C)/dtheta`` lie on a circle of radius ``sqrt(PR_B(1-PR_B))``."""
    response = section_response(e1, e2 * np.exp(-1j * chi), theta, phi)
    amplitude_sq = response.pr_b * (1 - response.pr_b)
    radius_sq = (response.pr_c - 0.5) ** 2 + response.dpr_c_dtheta ** 2
    assert radius_sq == pytest.approx(amplitude_sq, abs=1e-12)


@pytest.mark.parametrize('splitting_errors', [(0.0, 0.0), (0.05, -0.03), (-0.12, 0.09)],
                         ids=['ideal', 'small-errors', 'large-errors'])
def test_section_derivatives_match_finite_differences(rng, splitting_errors):
    size = 200
    a1 = rng.standard_normal(size) + 1j * rng.standard_normal(size)
    a2 = rng.standard_normal(size) + 1j * rng.standard_normal(size)
    theta = rng.uniform(0, 2 * PI, size)
    phi = rng.uniform(0, 2 * PI, size)
    step = 1e-6

    def response(theta_, phi_):
        return section_response(a1, a2, theta_, phi_, *splitting_errors)

    base = response(theta, phi)
    fd_phi = (response(theta, phi + step).pr_b - response(theta, phi - step).pr_b) / (2 * step)
    fd_theta = (response(theta + step, phi).pr_c
                - response(theta - step, phi).pr_c) / (2 * step)
    np.testing.assert_allclose(base.dpr_b_dphi, fd_phi, atol=1e-8)
    np.testing.assert_allclose(base.dpr_c_dtheta, fd_theta, atol=1e-8)
    # The derivatives carry information: they are not trivially zero.
    assert np.max(np.abs(base.dpr_b_dphi)) > 0.1
    assert np.max(np.abs(base.dpr_c_dtheta)) > 0.1


def test_section_response_broadcasts_like_scalar_calls(rng):
    a1 = rng.standard_normal((3, 4)) + 1j * rng.standard_normal((3, 4))
    a2 = rng.standard_normal((3, 4)) + 1j * rng.standard_normal((3, 4))
    theta = rng.uniform(0, 2 * PI, (3, 1))
    phi = rng.uniform(0, 2 * PI, (1, 4))
    batch = section_response(a1, a2, theta, phi)
    for i in range(3):
        for k in range(4):
            one = section_response(a1[i, k], a2[i, k], theta[i, 0], phi[0, k])
            assert batch.pr_b[i, k] == pytest.approx(float(one.pr_b), abs=1e-14)
            assert batch.pr_c[i, k] == pytest.approx(float(one.pr_c), abs=1e-14)
            assert batch.dpr_b_dphi[i, k] == pytest.approx(float(one.dpr_b_dphi), abs=1e-14)
            assert batch.dpr_c_dtheta[i, k] == pytest.approx(float(one.dpr_c_dtheta),
                                                             abs=1e-14)


def test_dark_mzi_has_pr_one_half_and_no_slope():
    """No light: PRs are 1/2, derivatives 0 (unobservable), and no division warning."""
    a1 = np.array([0.0, 0.0, 0.6])
    a2 = np.array([0.0, 0.0, 0.8j])
    with warnings.catch_warnings():
        warnings.simplefilter('error')
        response = section_response(a1, a2, 0.3, 1.1)
    np.testing.assert_array_equal(response.pr_b[:2], [0.5, 0.5])
    np.testing.assert_array_equal(response.pr_c[:2], [0.5, 0.5])
    np.testing.assert_array_equal(response.dpr_b_dphi[:2], [0.0, 0.0])
    np.testing.assert_array_equal(response.dpr_c_dtheta[:2], [0.0, 0.0])
    # The lit MZI next to them is unaffected.
    lit = section_response(0.6, 0.8j, 0.3, 1.1)
    assert response.pr_b[2] == pytest.approx(float(lit.pr_b), abs=1e-15)
    assert response.dpr_c_dtheta[2] == pytest.approx(float(lit.dpr_c_dtheta), abs=1e-15)


# --- phase detector (Eqs. 7-8) and coherent receiver (Eq. 4) ------------------------------

def _detector_powers(a1, a2, phi):
    fields = mzi_fields(a1, a2, PI / 2, phi)
    return np.abs(fields.c1) ** 2, np.abs(fields.c2) ** 2, np.abs(fields.b2) ** 2


@settings(max_examples=80, deadline=None)
@given(chi_a=angles, phi=angles, amplitude=amplitudes, common=angles)
def test_phase_detector_returns_minus_chi_plus_phi(chi_a, phi, amplitude, common):
    """With ``theta = pi/2`` and equal input powers, Eq. 8 gives ``-(chi_A + phi)``."""
    a1 = amplitude * np.exp(1j * common)
    a2 = amplitude * np.exp(1j * (common - chi_a))
    chi = phase_detector_chi(*_detector_powers(a1, a2, phi))
    assert -PI <= chi <= PI
    assert wrapped_distance(chi, -(chi_a + phi)) < 1e-9


@pytest.mark.parametrize('power_a1', [0.2, 0.5, 0.8], ids=['pr20', 'pr50', 'pr80'])
def test_phase_detector_is_insensitive_to_the_power_split(power_a1, rng):
    """Eq. 8 divides out ``E1 E2``: any power split with both inputs lit gives the phase."""
    chi_a = rng.uniform(-PI, PI, 50)
    phi = rng.uniform(0, 2 * PI, 50)
    a1 = np.sqrt(power_a1)
    a2 = np.sqrt(1 - power_a1) * np.exp(-1j * chi_a)
    chi = phase_detector_chi(*_detector_powers(a1, a2, phi))
    assert np.max(wrapped_distance(chi, -(chi_a + phi))) < 1e-9


def _receiver_intensities(e1, e2):
    """Ideal 90-degree hybrid: ``h = |E1 +- E2|^2/4``, ``g = |E1 +- j E2|^2/4``."""
    return (np.abs(e1 + 1j * e2) ** 2 / 4, np.abs(e1 - 1j * e2) ** 2 / 4,
            np.abs(e1 + e2) ** 2 / 4, np.abs(e1 - e2) ** 2 / 4)


@settings(max_examples=80, deadline=None)
@given(e1=amplitudes, e2=amplitudes, phase_1=angles, phase_2=angles)
def test_receiver_recovers_chi_equal_arg_e1_minus_arg_e2(e1, e2, phase_1, phase_2):
    field_1 = e1 * np.exp(1j * phase_1)
    field_2 = e2 * np.exp(1j * phase_2)
    g_plus, g_minus, h_plus, h_minus = _receiver_intensities(field_1, field_2)
    chi = receiver_chi(g_plus, g_minus, h_plus, h_minus)
    assert wrapped_distance(chi, phase_1 - phase_2) < 1e-9


def test_receiver_reads_paper_output_phase():
    output = mzi_transfer(PAPER_THETA, PAPER_PHI) @ PAPER_INPUT
    chi = receiver_chi(*_receiver_intensities(output[0], output[1]))
    assert chi / PI == pytest.approx(0.218, abs=1e-3)


@pytest.mark.parametrize('theta', [0.1 * PI, 0.5 * PI, 0.9 * PI, 1.1 * PI, 1.5 * PI, 1.9 * PI],
                         ids=['0.1pi', '0.5pi', '0.9pi', '1.1pi', '1.5pi', '1.9pi'])
def test_receiver_calibration_input_gives_only_zero_or_pi(theta):
    """Supplement 1: input ``[1, 0]`` gives ``[sin(theta/2), cos(theta/2)]``: chi_C is 0 or pi."""
    output = mzi_transfer(theta, phi=0.77) @ np.array([1.0, 0.0])
    chi = receiver_chi(*_receiver_intensities(output[0], output[1]))
    expected = 0.0 if theta < PI else PI
    assert wrapped_distance(chi, expected) < 1e-9
