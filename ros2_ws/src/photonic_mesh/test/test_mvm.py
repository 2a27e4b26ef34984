"""Matrix-vector products from measured readings (paper Sec. 4.3, Supplement 1).

Expected values are built independently: generator vectors from the MZI
transfer matrix of Eq. 1, relative phases from explicit complex numbers,
matrix estimates checked by rebuilding the measured PRs from the fields.
"""

import numpy as np
from photonic_mesh.mesh import decompose, mesh_layout, mesh_unitary, MeshPhases
from photonic_mesh.metrics import fidelity, fidelity_free_output_phases
from photonic_mesh.mvm import (circular_mean, estimated_unitary, expected_output,
                               generator_setting, generator_vector, known_receiver_chi,
                               output_vector, PAPER_MVM_INPUTS, phases_from_prs,
                               power_ratios, product_result, random_inputs,
                               receiver_amplitudes,
                               receiver_offsets, relative_phases, screen_setpoints,
                               with_output_phases, flat_input, phase_bias)
from photonic_mesh.mzi import mzi_transfer
from photonic_mesh.programming import plan_targets
import pytest
from scipy.stats import unitary_group

PAPER_T = mzi_transfer(0.15 * np.pi, 1.8 * np.pi)


@pytest.mark.parametrize('psi', np.linspace(0.05, 2 * np.pi - 0.05, 23))
def test_generator_vector_matches_a_balanced_mzi(psi: float) -> None:
    # The generator is an MZI with theta = psi fed on its first input.
    out = mzi_transfer(psi, 0.0) @ np.array([1.0, 0.0])
    pr_a = abs(out[0]) ** 2
    slope = 1 if np.sin(psi) > 0 else -1  # d sin^2(psi/2) / d psi = sin(psi) / 2
    made = generator_vector(pr_a, slope)
    overlap = abs(np.vdot(made, out)) ** 2
    assert overlap == pytest.approx(1.0, abs=1e-12)


def test_paper_inputs_are_the_nine_vectors() -> None:
    vectors = [generator_vector(pr, slope) for pr, slope in PAPER_MVM_INPUTS]
    assert len(vectors) == 9
    assert np.allclose(vectors[0], [np.sqrt(0.5), np.sqrt(0.5)])
    chis = [relative_phases(v)[0] for v in vectors[1:]]
    assert np.allclose(np.abs(chis), [0, 0, 0, 0, np.pi, np.pi, np.pi, np.pi])
    assert sorted({round(abs(v[0]) ** 2, 6) for v in vectors}) == [0.2, 0.4, 0.5, 0.6, 0.8]


def test_generator_setting_round_trips_and_rejects_other_phases() -> None:
    for pr, slope in PAPER_MVM_INPUTS:
        got_pr, got_slope = generator_setting(1j * generator_vector(pr, slope))
        assert got_pr == pytest.approx(pr)
        assert got_slope == slope
    with pytest.raises(ValueError, match='0 or pi'):
        generator_setting([1.0, 1j])
    with pytest.raises(ValueError, match='PR'):
        generator_vector(1.5, 1)


def test_relative_phases_and_output_vector_invert_each_other() -> None:
    rng = np.random.default_rng(4)
    y = rng.standard_normal(5) + 1j * rng.standard_normal(5)
    y /= np.linalg.norm(y)
    chi = relative_phases(y)
    assert np.allclose(chi, np.angle(y[:-1] / y[1:]))
    rebuilt = output_vector(np.abs(y) ** 2, chi, reference=y)
    assert np.allclose(rebuilt, y)


def test_power_ratios_refuse_darkness() -> None:
    assert np.allclose(power_ratios([1.0, 3.0]), [0.25, 0.75])
    with pytest.raises(ValueError, match='no light'):
        power_ratios([0.0, -1e-12])


def test_receiver_offsets_use_a_circular_mean() -> None:
    # Offsets near +-pi must not average to 0.
    measured = np.array([[np.pi - 0.01, 0.3], [-np.pi + 0.03, 0.31]])
    offsets = receiver_offsets(measured, [0.0, 0.1])
    assert offsets[0] == pytest.approx(np.pi + 0.01 - 2 * np.pi, abs=1e-9) or \
        offsets[0] == pytest.approx(-np.pi + 0.01, abs=1e-9)
    assert offsets[1] == pytest.approx(0.205, abs=1e-9)
    assert circular_mean([0.1, 0.2, 0.3]) == pytest.approx(0.2)


def test_supplement1_known_state_is_zero_for_theta_below_pi() -> None:
    # V_A = [1, 0] through the gate: chi_C is 0 for 0 < theta < pi, pi above.
    for theta, expected in ((0.15 * np.pi, 0.0), (0.9 * np.pi, 0.0), (1.4 * np.pi, np.pi)):
        for phi in (0.0, 1.8 * np.pi):
            phases = MeshPhases(mesh_layout(2), np.array([theta]), np.array([phi]), np.zeros(2))
            assert np.allclose(mesh_unitary(phases), mzi_transfer(theta, phi))
            chi = known_receiver_chi(phases, [1.0, 0.0])
            assert abs(np.angle(np.exp(1j * (chi[0] - expected)))) < 1e-9


def test_product_result_of_the_paper_gate() -> None:
    x = generator_vector(0.2, -1)
    y = PAPER_T @ x
    result = product_result(PAPER_T, x, np.abs(y) ** 2, relative_phases(y))
    assert np.allclose(result.expected, y)
    assert np.allclose(result.measured, y)
    assert np.max(np.abs(result.errors.power_errors)) < 1e-12
    assert np.max(np.abs(result.errors.phase_errors)) < 1e-12
    off = product_result(PAPER_T, x, np.abs(y) ** 2 + [0.01, -0.01], relative_phases(y) + 0.02)
    assert np.allclose(off.errors.power_errors, [0.01, -0.01])
    assert np.allclose(off.errors.phase_errors, [0.02])


def test_expected_output_normalises_the_input() -> None:
    assert np.allclose(expected_output(PAPER_T, [2.0, 0.0]), PAPER_T[:, 0])


@pytest.mark.parametrize('n_modes,topology', [(2, 'clements'), (4, 'clements'),
                                              (6, 'clements'), (5, 'reck')])
def test_phases_from_target_prs_rebuild_the_target(n_modes: int, topology: str) -> None:
    rng = np.random.default_rng(n_modes)
    target = unitary_group.rvs(n_modes, random_state=n_modes)
    phases = decompose(target, topology)
    x = rng.standard_normal(n_modes) + 1j * rng.standard_normal(n_modes)
    plan = plan_targets(phases, x)
    prs = {t.section_id: t.target_pr for t in plan.targets}
    slopes = {t.section_id: t.slope for t in plan.targets}
    estimate = estimated_unitary(phases.layout, x, prs, slopes)
    assert fidelity_free_output_phases(target, estimate) == pytest.approx(1.0, abs=1e-9)
    solved = phases_from_prs(phases.layout, x, prs, slopes)
    assert np.allclose(np.exp(1j * solved.theta), np.exp(1j * phases.theta), atol=1e-7)


def test_phases_from_prs_see_a_pr_error() -> None:
    phases = decompose(PAPER_T)
    x = np.array([1.0, 1.0]) / np.sqrt(2)
    plan = plan_targets(phases, x)
    prs = {t.section_id: t.target_pr for t in plan.targets}
    slopes = {t.section_id: t.slope for t in plan.targets}
    exact = estimated_unitary(phases.layout, x, prs, slopes)
    assert fidelity(PAPER_T, exact) == pytest.approx(1.0, abs=1e-9)
    prs['mzi_c0_r0_theta'] += 0.01
    worse = estimated_unitary(phases.layout, x, prs, slopes)
    assert 0.99 < fidelity(PAPER_T, worse) < 1.0 - 1e-6
    assert np.allclose(mesh_unitary(phases), PAPER_T, atol=1e-9)


@pytest.mark.parametrize('chi', np.linspace(-np.pi + 0.01, np.pi, 17))
def test_screen_setpoint_picks_the_phase_by_its_slope(chi: float) -> None:
    # PR(x) = 1/2 + A sin(x): the setpoint's PR and slope sign single out x = chi.
    amplitude = 0.3
    [(pr, slope)] = screen_setpoints([chi], [amplitude])
    grid = np.linspace(-np.pi, np.pi, 20001)
    pr_grid = 0.5 + amplitude * np.sin(grid)
    on_slope = np.sign(np.cos(grid)) == slope
    best = grid[on_slope][np.argmin(np.abs(pr_grid[on_slope] - pr))]
    assert abs(np.angle(np.exp(1j * (best - chi)))) < 1e-3


def test_receiver_amplitudes_are_half_for_equal_powers_and_zero_when_dark() -> None:
    assert np.allclose(receiver_amplitudes([1.0, 1.0, 0.0, 4.0]), [0.5, 0.0, 0.0])
    assert receiver_amplitudes([1.0, 4.0])[0] == pytest.approx(2.0 / 5.0)


def test_with_output_phases_gives_the_wanted_relative_phases() -> None:
    u = unitary_group.rvs(5, random_state=3)
    x = np.exp(1j * np.arange(5)) / np.sqrt(5)
    wanted = np.array([0.3, -1.2, 2.0, 3.1])
    v = with_output_phases(u, x, wanted)
    assert np.allclose(np.angle(np.exp(1j * (relative_phases(v @ x) - wanted))), 0, atol=1e-12)
    assert np.allclose(np.abs(v), np.abs(u))
    assert np.allclose(v[0], u[0])


def test_flat_input_gives_equal_amplitudes_and_the_wanted_phases() -> None:
    u = unitary_group.rvs(6, random_state=8)
    wanted = np.array([0.4, -2.0, 1.1, 3.0, -0.3])
    x = flat_input(u, wanted)
    assert np.linalg.norm(x) == pytest.approx(1.0)
    assert np.allclose(np.abs(u @ x), 1 / np.sqrt(6))
    assert np.allclose(np.angle(np.exp(1j * (relative_phases(u @ x) - wanted))), 0, atol=1e-12)
    with pytest.raises(ValueError, match='6 outputs need 5 relative phases, got 2'):
        flat_input(u, [0.1, 0.2])


def test_phase_bias_is_the_screen_move_that_best_aligns_the_measured_matrix() -> None:
    n = 6
    u = unitary_group.rvs(n, random_state=1)
    rng = np.random.default_rng(0)
    # Realised in the receivers' frame: U, an error, and per-output phases to remove.
    realised = np.diag(np.exp(1j * np.array([0.0, 0.05, -0.03, 0.1, 0.0, 0.02]))) @ (
        u + 0.02 * (rng.standard_normal((n, n)) + 1j * rng.standard_normal((n, n))))
    probes = rng.standard_normal((30, n)) + 1j * rng.standard_normal((30, n))
    chi = relative_phases((probes @ realised.T).T).T
    measured = np.diag(np.exp(1j * rng.uniform(-3, 3, n))) @ realised   # verify's: up to D
    bias = phase_bias(u, measured, probes, chi)
    rows = np.angle(np.sum(realised * u.conj(), axis=1))
    assert np.allclose(bias, rows[:-1] - rows[1:], atol=1e-12)
    # The screen moving every output by -bias leaves the best-aligned matrix.
    moved = np.diag(np.exp(1j * np.concatenate([[0.0], np.cumsum(bias)]))) @ realised
    assert np.allclose(phase_bias(u, moved, probes, relative_phases((probes @ moved.T).T).T), 0,
                       atol=1e-12)


def test_random_inputs_are_seeded_unit_vectors():
    inputs = random_inputs(8, 5, np.random.default_rng(3))
    assert inputs.shape == (8, 5) and inputs.dtype == complex
    assert np.allclose(np.linalg.norm(inputs, axis=1), 1.0)
    assert np.array_equal(inputs, random_inputs(8, 5, np.random.default_rng(3)))
    assert not np.allclose(inputs[0], inputs[1])
