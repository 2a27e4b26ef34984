"""Error-aware planning (correction) and in-situ characterisation of a mesh's passive optics."""

import numpy as np
import pytest
from scipy.stats import unitary_group

from photonic_mesh.characterisation import characterise_mesh
from photonic_mesh.chip import Chip
from photonic_mesh.closed_loop import ClosedLoop, controller_config, plan_for_unitary
from photonic_mesh.correction import PassiveModel, fit_phases, model_unitary, \
    offset_targets, plan_device_targets, realised_phases
from photonic_mesh.mesh import decompose, mesh_layout, mesh_unitary, MeshPhases
from photonic_mesh.metrics import fidelity_free_output_phases, wrap_phase
from photonic_mesh.profiles import IDEAL, PAPER
from photonic_mesh.programming import plan_targets


def _model(n: int, rng: np.random.Generator, arms: float = 0.0) -> PassiveModel:
    layout = mesh_layout(n)
    sites = len(layout.sites)
    return PassiveModel(layout, 0.01 * rng.standard_normal((sites, 2)),
                        1 + arms * rng.standard_normal((sites, 4)), np.ones((sites, 3)))


def test_ideal_model_reproduces_the_decomposition() -> None:
    target = unitary_group.rvs(5, random_state=1)
    model = PassiveModel.ideal(mesh_layout(5))
    phases = decompose(target)
    assert np.allclose(model_unitary(model, phases.theta, phases.phi)
                       * np.exp(-1j * phases.output_phases)[:, None], mesh_unitary(phases))
    fit = fit_phases(target, model)
    assert fit.model_fidelity > 1 - 1e-12


def test_fit_corrects_coupler_errors_that_the_ideal_phases_do_not() -> None:
    target = unitary_group.rvs(6, random_state=2)
    model = _model(6, np.random.default_rng(3))
    ideal = decompose(target)
    realised = model_unitary(model, ideal.theta, ideal.phi)
    assert fidelity_free_output_phases(target, realised) < 0.999
    fit = fit_phases(target, model)
    assert fit.model_fidelity > 1 - 1e-9
    realised = model_unitary(model, fit.phases.theta, fit.phases.phi)
    assert fidelity_free_output_phases(target, realised) > 1 - 1e-9


def test_a_fit_started_from_nearby_phases_stays_near_them() -> None:
    rng = np.random.default_rng(5)
    model = _model(6, rng)
    target = unitary_group.rvs(6, random_state=5)
    first = fit_phases(target, model).phases
    nudged = target @ np.diag(np.exp(1e-3j * np.arange(6)))
    warm = fit_phases(nudged, model, start=first)
    assert warm.model_fidelity > 1 - 1e-9
    moved = np.angle(np.exp(1j * (np.concatenate([warm.phases.theta, warm.phases.phi])
                                  - np.concatenate([first.theta, first.phi]))))
    assert np.max(np.abs(moved)) < 0.05
    with pytest.raises(ValueError, match='start phases are for a 4-mode'):
        fit_phases(target, model, start=decompose(unitary_group.rvs(4, random_state=1)))


def test_the_realised_phases_are_found_behind_output_phases_and_loss() -> None:
    model = _model(6, np.random.default_rng(6), arms=0.01)
    planned = fit_phases(unitary_group.rvs(6, random_state=6), model).phases
    rng = np.random.default_rng(7)
    actual = MeshPhases(planned.layout, planned.theta + 0.03 * rng.standard_normal(15),
                        planned.phi + 0.03 * rng.standard_normal(15), planned.output_phases)
    measured = 0.7 * np.exp(1j * rng.uniform(0, 6, 6))[:, None] * model_unitary(
        model, actual.theta, actual.phi)
    fit = realised_phases(measured, model, planned)
    assert fit.model_fidelity > 1 - 1e-10
    assert np.allclose(wrap_phase(fit.phases.theta - actual.theta), 0, atol=1e-6)
    assert np.allclose(wrap_phase(fit.phases.phi - actual.phi), 0, atol=1e-6)
    with pytest.raises(ValueError, match='6 x 6 finite numbers'):
        realised_phases(measured[:4, :4], model, planned)


def test_offset_targets_move_each_target_by_what_separates_the_phases() -> None:
    model = _model(4, np.random.default_rng(8), arms=0.01)
    planned = fit_phases(unitary_group.rvs(4, random_state=8), model).phases
    plan = plan_device_targets(planned, model, np.ones(4) / 2)
    assert offset_targets(plan, model, planned, planned) == plan
    moved = MeshPhases(planned.layout, planned.theta + 0.01, planned.phi, planned.output_phases)
    shifted = offset_targets(plan, model, planned, moved)
    there = plan_device_targets(moved, model, np.ones(4) / 2)
    for old, new, far in zip(plan.targets, shifted.targets, there.targets):
        assert new.target_pr == pytest.approx(2 * old.target_pr - far.target_pr)
        assert new.slope == old.slope
    far_off = MeshPhases(planned.layout, planned.theta + 1.0, planned.phi, planned.output_phases)
    capped = offset_targets(plan, model, planned, far_off, max_move_rad=0.1)
    moves = [abs(new.target_pr - old.target_pr) / old.observability
             for old, new in zip(plan.targets, capped.targets)]
    assert max(moves) == pytest.approx(0.1)


def test_device_targets_on_an_ideal_model_are_the_ideal_targets() -> None:
    phases = decompose(unitary_group.rvs(4, random_state=4))
    vector = np.exp(1j * np.arange(4)) / 2
    ideal = plan_targets(phases, vector)
    device = plan_device_targets(phases, PassiveModel.ideal(phases.layout), vector)
    for a, b in zip(ideal.targets, device.targets):
        assert a.section_id == b.section_id and a.slope == b.slope
        assert a.target_pr == pytest.approx(b.target_pr, abs=1e-12)
        assert a.observability == pytest.approx(b.observability, rel=1e-4, abs=1e-8)


def _passive_only(**changes: object):
    passive = dict(coupler_error_rad=0.01, arm_imbalance_db=0.05, responsivity_spread=0.002)
    return IDEAL.with_changes(**{**passive, **changes})


def test_locking_to_targets_planned_on_the_true_model_reaches_its_fidelity() -> None:
    n = 6
    chip = Chip.mesh(n, 'clements', _passive_only(), np.random.default_rng(5))
    target = unitary_group.rvs(n, random_state=5)
    rng = np.random.default_rng(6)
    truth = chip.passive_truth()
    plan, _ = plan_for_unitary(target, 'clements', rng, truth)
    chip.set_input_vector(plan.calibration_vector)
    loop = ClosedLoop(chip, controller_config(chip.profile), dark_samples=0)
    loop.set_plan({t.section_id: (t.target_pr, t.slope) for t in plan.targets})
    loop.set_powers(rng.uniform(0, chip.profile.heater_p_max_w, len(chip.sections)))
    assert loop.run_until_locked(1000) is not None
    fid = fidelity_free_output_phases(target, chip.truth().unitary)
    assert fid == pytest.approx(fit_phases(target, truth).model_fidelity, abs=1e-5)
    ideal_chip = Chip.mesh(n, 'clements', _passive_only(), np.random.default_rng(5))
    ideal_plan, _ = plan_for_unitary(target, 'clements', np.random.default_rng(6))
    ideal_chip.set_input_vector(ideal_plan.calibration_vector)
    loop = ClosedLoop(ideal_chip, controller_config(chip.profile), dark_samples=0)
    loop.set_plan({t.section_id: (t.target_pr, t.slope) for t in ideal_plan.targets})
    loop.set_powers(rng.uniform(0, chip.profile.heater_p_max_w, len(chip.sections)))
    loop.run_until_locked(1000)
    assert 1 - fid < 0.3 * (1 - fidelity_free_output_phases(target, ideal_chip.truth().unitary))


def _ratios(model: PassiveModel) -> dict[str, np.ndarray]:
    """Return what the characterisation can see: couplers and ratios within each MZI."""
    arms, gains = model.arm_transmission, model.detector_gain
    return {'e1': model.coupler_errors[:, 0], 'e2': model.coupler_errors[:, 1],
            'internal arms': arms[:, 3] / arms[:, 2], 'C2/C1': gains[:, 2] / gains[:, 1],
            'B2/C1': gains[:, 0] / gains[:, 1]}


def test_characterisation_is_exact_without_noise_or_crosstalk() -> None:
    chip = Chip.mesh(4, 'clements', _passive_only(), np.random.default_rng(7))
    found = characterise_mesh(chip, np.random.default_rng(8), passes=2, points=13, samples=1)
    estimate, truth = _ratios(found.model), _ratios(chip.passive_truth())
    for key in estimate:
        # e1 is first order in the bar states' faint leak.
        assert np.allclose(estimate[key], truth[key], atol=1e-6), key


def test_characterisation_finds_each_input_arms_transmission_with_equal_detectors() -> None:
    chip = Chip.mesh(4, 'clements', _passive_only(responsivity_spread=0.0),
                     np.random.default_rng(7))
    found = characterise_mesh(chip, np.random.default_rng(8), passes=1, points=13, samples=1)
    arms = chip.passive_truth().arm_transmission
    # The model folds the upper internal arm into the input arms (the same MZI).
    truth = np.stack([arms[:, 0] * arms[:, 2], arms[:, 1] * arms[:, 2]], axis=1)
    # Beyond column 0 the bar states leak a little (first order, 1e-5 here).
    assert np.allclose(found.model.arm_transmission[:, :2], truth, rtol=1e-4)
    assert not np.allclose(truth, 1.0, rtol=1e-3)


def test_characterisation_on_the_paper_profile_beats_knowing_nothing() -> None:
    chip = Chip.mesh(4, 'clements', PAPER, np.random.default_rng(9))
    found = characterise_mesh(chip, np.random.default_rng(10))
    truth = chip.passive_truth()
    error = np.sqrt(np.mean((found.model.coupler_errors - truth.coupler_errors) ** 2))
    assert error < 0.4 * np.sqrt(np.mean(truth.coupler_errors ** 2))
    assert found.ticks > 0 and np.all(found.phi_weight > 0) and np.all(found.theta_weight > 0)


def test_a_model_survives_json_and_refuses_another_mesh() -> None:
    import json
    chip = Chip.mesh(4, 'clements', PAPER, np.random.default_rng(3))
    model = chip.passive_truth()
    back = PassiveModel.from_dict(json.loads(json.dumps(model.to_dict())), chip.layout)
    for name in ('coupler_errors', 'arm_transmission', 'detector_gain'):
        assert np.array_equal(getattr(back, name), getattr(model, name))
    with pytest.raises(ValueError, match='another mesh .*not this 6-mode clements'):
        PassiveModel.from_dict(model.to_dict(), mesh_layout(6, 'clements'))
    broken = {**model.to_dict(), 'detector_gain': [[1.0, 1.0]] * len(chip.layout.sites)}
    with pytest.raises(ValueError, match='detector_gain must be 6 rows of 3 finite numbers'):
        PassiveModel.from_dict(broken, chip.layout)
    with pytest.raises(ValueError, match='not a passive model'):
        PassiveModel.from_dict({'site_ids': []}, chip.layout)


class _DarkInputRng:
    """A generator whose complex normal draw (the interference pass's input) leaves mode 1 dark."""

    def __init__(self, seed: int) -> None:
        self.rng = np.random.default_rng(seed)

    def standard_normal(self, n: int) -> np.ndarray:
        draw = self.rng.standard_normal(n)
        draw[1] = 0.0
        return draw

    def uniform(self, low: float, high: float, size: int) -> np.ndarray:
        return self.rng.uniform(low, high, size)


def test_an_interference_pass_with_a_dark_input_neither_biases_nor_outweighs_the_others() -> None:
    # Mode 1 dark: column 0's first MZI has one lit input, so its arms are
    # balanced and the pass says nothing of its second coupler. A dark
    # reading's noise taken as the input's level once gave a 36 % low B2
    # gain there, with more weight than any other pass (16 x 16, paper).
    chip = Chip.mesh(4, 'clements', PAPER, np.random.default_rng(11))
    found = characterise_mesh(chip, _DarkInputRng(12), passes=1)
    site = int(chip.layout.column_groups[0][0])
    assert chip.layout.rows[site] == 0
    truth = chip.passive_truth().detector_gain[site]
    estimate = found.model.detector_gain[site]
    assert abs(estimate[0] / estimate[1] - truth[0] / truth[1]) < 0.01
    lit = np.delete(found.theta_weight, site)
    assert found.theta_weight[site] < 1e-3 * np.median(lit)
