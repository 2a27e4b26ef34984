"""Measuring the realised matrix with the chip's own detectors and receivers."""

import numpy as np
import pytest
from scipy.stats import unitary_group

from photonic_mesh.chip import Chip
from photonic_mesh.closed_loop import ClosedLoop, controller_config, lock_mesh, \
    plan_for_unitary, verify_mesh
from photonic_mesh.metrics import fidelity_free_output_phases
from photonic_mesh.profiles import IDEAL, PAPER
from photonic_mesh.mzi import receiver_chi
from photonic_mesh.verify import compare, probe_vectors, reconstruct, \
    reconstruct_with_receivers


def _receiver_readings(outputs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Return gp, gm, hp, hm of imperfect receivers: hybrid phase, quadrature error, imbalance."""
    n, k = outputs.shape
    offset = rng.uniform(0, 2 * np.pi, n - 1)[:, None]
    quadrature = 0.05 * rng.standard_normal(n - 1)[:, None]
    gains = 1 + 0.02 * rng.standard_normal((n - 1, 4, 1))
    u, w = outputs[:-1], outputs[1:] * np.exp(-1j * offset)
    wq = 1j * w * np.exp(1j * quadrature)
    diodes = np.stack([np.abs(u + wq) ** 2, np.abs(u - wq) ** 2, np.abs(u + w) ** 2,
                       np.abs(u - w) ** 2], axis=1) / 4
    return 0.3 * gains * diodes


def test_reconstruct_recovers_a_matrix_through_imperfect_receivers() -> None:
    rng = np.random.default_rng(1)
    target = unitary_group.rvs(5, random_state=1)
    probes = probe_vectors(5, rng)
    outputs = target @ probes
    measured = reconstruct(probes, np.abs(outputs) ** 2, _receiver_readings(outputs, rng))
    assert fidelity_free_output_phases(target, measured) > 1 - 1e-9
    result = compare(target, measured, probes.shape[1])
    assert np.max(np.abs(result.amplitude_errors)) < 1e-5
    assert np.max(np.abs(result.phase_errors)) < 1e-4


def test_the_fitted_receivers_read_other_inputs_phases_without_eq_4s_bend() -> None:
    target = unitary_group.rvs(5, random_state=2)
    probes = probe_vectors(5, np.random.default_rng(2))
    outputs = target @ probes
    # The same receivers (same seed) read the probes and then 200 other inputs.
    _, fit = reconstruct_with_receivers(probes, np.abs(outputs) ** 2,
                                        _receiver_readings(outputs, np.random.default_rng(7)))
    others = target @ probe_vectors(5, np.random.default_rng(3), 200)
    readings = _receiver_readings(others, np.random.default_rng(7))
    true = np.angle(others[:-1] * others[1:].conj())

    def spread(chi):   # what is left after each receiver's constant offset
        error = np.angle(np.exp(1j * (chi - true)))
        centred = error - error.mean(axis=1, keepdims=True)
        return np.max(np.abs(np.angle(np.exp(1j * centred))))
    eq_4 = receiver_chi(*readings.transpose(1, 0, 2))
    assert spread(eq_4) > 0.02                         # the bend the fit takes out
    assert spread(fit.phases(np.abs(others) ** 2, readings)) < 1e-6
    one = fit.phases(np.abs(others[:, 0]) ** 2, readings[:, :, 0])
    np.testing.assert_allclose(one, fit.phases(np.abs(others) ** 2, readings)[:, 0])
    with pytest.raises(ValueError, match='the fit is for 4 receivers'):
        fit.phases(np.ones(4), readings[:3, :, 0])


def test_reconstruct_is_not_fooled_into_the_target() -> None:
    rng = np.random.default_rng(2)
    target = unitary_group.rvs(4, random_state=2)
    other = unitary_group.rvs(4, random_state=3)
    probes = probe_vectors(4, rng)
    outputs = other @ probes
    measured = reconstruct(probes, np.abs(outputs) ** 2, _receiver_readings(outputs, rng))
    assert fidelity_free_output_phases(target, measured) == pytest.approx(
        fidelity_free_output_phases(target, other), abs=1e-8)


def test_too_few_probes_is_refused() -> None:
    with pytest.raises(ValueError, match='at least 5 probes'):
        probe_vectors(4, np.random.default_rng(0), 4)


def test_verify_mesh_on_an_ideal_chip_measures_the_truth_and_resumes() -> None:
    chip = Chip.mesh(4, 'clements', IDEAL, np.random.default_rng(4))
    target = unitary_group.rvs(4, random_state=4)
    rng = np.random.default_rng(5)
    plan, _ = plan_for_unitary(target, 'clements', rng)
    chip.set_input_vector(plan.calibration_vector)
    loop = ClosedLoop(chip, controller_config(IDEAL))
    loop.set_plan({t.section_id: (t.target_pr, t.slope) for t in plan.targets})
    loop.set_powers(rng.uniform(0, IDEAL.heater_p_max_w, len(chip.sections)))
    assert loop.run_until_locked(500) is not None
    truth = fidelity_free_output_phases(target, chip.truth().unitary)
    result = verify_mesh(loop, target, rng)
    assert result.fidelity == pytest.approx(truth, abs=1e-9)
    assert np.allclose(chip.input_vector, plan.calibration_vector / np.linalg.norm(
        plan.calibration_vector))
    assert np.all(loop.bank.active)


def test_the_paper_profile_estimate_tracks_the_ground_truth() -> None:
    chip = Chip.mesh(4, 'clements', PAPER, np.random.default_rng(6))
    target = unitary_group.rvs(4, random_state=6)
    config = controller_config(PAPER, lock_average=10)
    result = lock_mesh(target, chip, config, np.random.default_rng(7), verify=True)
    assert result.ticks_to_lock is not None
    assert result.estimated_fidelity is not None
    assert abs(result.estimated_fidelity - result.fidelity_free_output_phases) < 1e-3


@pytest.mark.parametrize('seed', [1609, 4])
def test_the_reconstruction_finds_the_matrix_that_explains_the_readings(seed: int) -> None:
    """Recorded probes of simulated 16x16 paper chips (chip and Haar seed ``seed``, verify).

    The alternation between matrix and receivers wanders there: on chip 1609
    its 60th iterate was 1.1e-2 from the true matrix and its best 1.3e-3; on
    chip 4 its best explained the readings 500 times worse than the truth,
    4e-3 from it. The descent from the best iterate ends within 1e-4.
    """
    from pathlib import Path
    data = np.load(Path(__file__).parent / 'data' / f'probes_16x16_paper_seed{seed}.npz')
    measured, _ = reconstruct_with_receivers(data['inputs'], data['powers'], data['receivers'])
    assert fidelity_free_output_phases(data['truth'], measured) > 0.9998
