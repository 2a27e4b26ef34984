"""The orchestrator's procedures without ROS: the bring-up driver on a simulated chip, the planner.

A stand-in for ``GraphClient`` answers from the core's ``Chip``, so these run
with asyncio alone; the graph tests (tests/test_orchestrator.py) cover the
same procedures through the real services.
"""

import asyncio
import subprocess
import sys
from types import SimpleNamespace

import numpy as np
from photonic_mesh.chip import Chip
from photonic_mesh.correction import model_unitary
from photonic_mesh.structure import make_structure
from photonic_mesh.metrics import fidelity_free_output_phases
from photonic_mesh.profiles import IDEAL
import pytest

from mvm_orchestrator.bringup import characterise
from mvm_orchestrator.errors import OrchestratorError
from mvm_orchestrator.planning import Planner
from mvm_orchestrator.simulated import run_experiment, SimulatedGraph

DT = 1e-3


class ChipGraph:
    """The part of ``GraphClient`` the bring-up uses, answered by a simulated chip."""

    def __init__(self, chip: Chip) -> None:
        self.chip = chip
        self.structure = chip.structure
        self.screen = self.structure.screen_section_ids
        self.mesh_sections = tuple(self.structure.section_ids)  # no psi on a mesh chip
        self.powers = dict.fromkeys(self.structure.heater_ids, 0.0)
        self.sent: list[dict[str, float]] = []
        self.sample = 0
        chip.laser_on = False
        dark = np.mean([self._step() for _ in range(4)], axis=0)
        chip.laser_on = True
        self.monitor = SimpleNamespace(dark_all=lambda: dark, latest_sample=0)
        self._params = {'characterisation': True, 'seed': 3, 'lock_timeout_s': 1.0,
                        'power_per_2pi_w': chip.profile.power_per_2pi_w,
                        'heater_p_max_w': chip.profile.heater_p_max_w}

    def _step(self) -> np.ndarray:
        volts = self.chip.heater_voltages_for_powers(list(self.powers.values()))
        self.sample += 1
        return self.chip.step(volts, DT)[:self.structure.n_transparent]

    def param(self, name: str) -> object:
        return self._params[name]

    async def until(self, predicate, timeout_s: float, what: str) -> None:
        assert predicate(), what

    async def ensure_dark(self) -> None:
        pass

    async def set_active(self, sections: tuple[str, ...], active: bool) -> None:
        assert not active

    async def set_input_vector(self, vector: np.ndarray) -> tuple[np.ndarray, int]:
        return self.chip.set_input_vector(vector), self.sample

    async def sweep(self, powers: dict[str, np.ndarray], points: int, samples: int
                    ) -> tuple[np.ndarray, int, int]:
        self.sent.append({s: np.array(p) for s, p in powers.items()})
        first, rows = self.sample, []
        for k in range(points):
            self.powers.update({s: float(p[k]) for s, p in powers.items()})
            rows.append(np.mean([self._step() for _ in range(samples)], axis=0))
        return np.array(rows), first, self.sample - 1


@pytest.fixture
def chip():
    profile = IDEAL.with_changes(coupler_error_rad=0.01, arm_imbalance_db=0.05,
                                 responsivity_spread=0.002)
    return Chip.mesh(4, 'clements', profile, np.random.default_rng(7))


def test_bring_up_driver_finds_a_noiseless_chips_couplers(chip):
    graph = ChipGraph(chip)
    found, first, last = asyncio.run(characterise(graph, passes=1, points=13, samples=1))
    truth = chip.passive_truth().coupler_errors
    assert np.allclose(found.model.coupler_errors, truth, atol=1e-6)
    assert 0 <= first < last < graph.sample
    # Every sweep schedules only held sections, and only those whose power changes.
    held, now = set(graph.mesh_sections + graph.screen), {}
    for step in graph.sent:
        assert step and set(step) <= held
        assert all(np.any(p != now.get(s, -1.0)) for s, p in step.items())
        now.update({s: p[-1] for s, p in step.items()})


def test_bring_up_needs_the_characterisation_parameter(chip):
    graph = ChipGraph(chip)
    graph._params['characterisation'] = False
    with pytest.raises(OrchestratorError, match='characterisation: true'):
        asyncio.run(characterise(graph, 1, 13, 1))


@pytest.mark.parametrize('change, message', [
    ({'n_modes': 3}, 'the chip has 4 modes'),
    ({'topology': 'diagonal'}, 'unknown topology'),
    ({'topology': 'reck'}, 'cannot implement a reck decomposition'),
    ({'unitary_real': [1.0]}, 'need 16 values each'),
    ({'timeout_s': -1.0}, 'timeout_s is -1.0: give a time in s > 0, or 0'),
    ({'timeout_s': float('nan')}, 'timeout_s is nan'),
], ids=['modes', 'unknown-topology', 'other-topology', 'size', 'negative-timeout',
        'nan-timeout'])
def test_planner_refuses_bad_goals(change, message):
    planner = Planner(make_structure('mesh', 4, 'clements'), 'mesh')
    goal = {'n_modes': 4, 'topology': '', 'unitary_real': np.eye(4).ravel(),
            'unitary_imag': np.zeros(16), 'timeout_s': 0.0, **change}
    with pytest.raises(ValueError, match=message):
        planner.validate_goal(SimpleNamespace(**goal))


def loop_graph(chip: Chip) -> SimulatedGraph:
    """Put the core's loops behind the graph's operations, heaters started anywhere."""
    graph = SimulatedGraph(chip)
    graph.loop.set_powers(np.random.default_rng(1).uniform(
        0, chip.profile.heater_p_max_w, len(graph.index)))
    return graph


def test_acquisition_by_columns_over_the_graph_programs_the_mesh():
    from photonic_mesh.acquisition import ColumnAcquisition
    from photonic_mesh.metrics import fidelity_free_output_phases
    from scipy.stats import unitary_group
    from mvm_orchestrator.acquisition import lock_by_columns
    chip = Chip.mesh(4, 'clements', IDEAL, np.random.default_rng(3))
    target = unitary_group.rvs(4, random_state=3)
    planner = Planner(chip.structure, 'mesh', 'columns')
    phases, _ = planner.plan(target, 'clements', 0, None)
    graph = loop_graph(chip)
    passes = asyncio.run(lock_by_columns(graph, planner.column_plans(phases),
                                         ColumnAcquisition(), 10.0, None, lambda: None))
    assert passes == 2        # nothing to settle without crosstalk: the second confirms
    assert not graph.loop.bank.active.any()
    assert fidelity_free_output_phases(target, chip.truth().unitary) > 1 - 1e-6


def test_acquisition_by_columns_that_never_settles_says_how_far_it_moved():
    from photonic_mesh.acquisition import ColumnAcquisition
    from scipy.stats import unitary_group
    from mvm_orchestrator.acquisition import lock_by_columns
    chip = Chip.mesh(4, 'clements', IDEAL, np.random.default_rng(3))
    planner = Planner(chip.structure, 'mesh', 'columns')
    phases, _ = planner.plan(unitary_group.rvs(4, random_state=3), 'clements', 0, None)
    with pytest.raises(OrchestratorError, match=r'did not settle in 1 passes: the last moved'):
        asyncio.run(lock_by_columns(loop_graph(chip), planner.column_plans(phases),
                                    ColumnAcquisition(max_passes=1), 10.0, None, lambda: None))


class LaggingGraph(SimulatedGraph):
    """Each call takes effect ``LAG`` samples late, as a service call does on the graph.

    While ``expected`` is set (the input and targets a lock applies), every
    sample counts the active loops that step on another input or target.
    """

    LAG = 5
    expected: tuple[np.ndarray, dict[str, tuple[float, int]]] | None = None
    mismatched = 0

    def _tick(self) -> np.ndarray:
        if self.expected is not None:
            vector, targets = self.expected
            bank, here = self.loop.bank, np.allclose(self.chip.input_vector, vector)
            self.mismatched += sum(1 for s, (pr, _) in targets.items()
                                   if bank.active[self.index[s]]
                                   and not (here and bank.target[self.index[s]] == pr))
        return super()._tick()

    def _lag(self) -> None:
        for _ in range(self.LAG):
            self._tick()

    async def set_active(self, sections, active):
        self._lag()
        await super().set_active(sections, active)

    async def set_input_vector(self, vector):
        self._lag()
        return await super().set_input_vector(vector)

    async def set_targets(self, targets):
        self._lag()
        await super().set_targets(targets)


def test_a_lock_runs_no_loop_before_its_input_and_targets_are_applied():
    """A relock after a probe: no loop steps on the probe towards its old target."""
    from photonic_mesh.validation import unit_vector
    from scipy.stats import unitary_group
    from mvm_orchestrator.planning import input_targets
    chip = Chip.mesh(4, 'clements', IDEAL, np.random.default_rng(3))
    target = unitary_group.rvs(4, random_state=3)
    _, plan = Planner(chip.structure, 'mesh').plan(target, 'clements', 0, None)
    graph = LaggingGraph(chip)
    asyncio.run(graph.lock(plan, 10.0))
    asyncio.run(graph.set_active(graph.mesh_sections, False))
    asyncio.run(graph.set_input_vector(np.eye(4)[1]))
    graph.expected = (unit_vector(plan.calibration_vector, 4),
                      input_targets(chip.structure, plan))
    asyncio.run(graph.lock(plan, 10.0))
    assert graph.mismatched == 0
    assert fidelity_free_output_phases(target, chip.truth().unitary) > 1 - 1e-6


def test_planner_refuses_an_unknown_acquisition_and_columns_on_the_paper_chip():
    with pytest.raises(ValueError, match="acquisition is 'rows': allowed are global, columns"):
        Planner(make_structure('mesh', 4, 'clements'), 'mesh', 'rows')
    with pytest.raises(ValueError, match='needs a mesh chip'):
        Planner(make_structure('paper'), 'paper', 'columns')


def test_a_products_input_is_normalised_whatever_its_finite_scale():
    """Issue 18 item 3: [1e200, 1e200] was applied as [0, 1] with an overflow warning."""
    mesh = Planner(make_structure('mesh', 2, 'clements'), 'mesh')
    np.testing.assert_allclose(mesh.check_vector([1e200, 1e200], [0, 0]), [2 ** -0.5] * 2)
    np.testing.assert_allclose(mesh.check_vector([1e-200, 0], [0, 0]), [1, 0])
    paper = Planner(make_structure('paper'), 'paper')
    np.testing.assert_allclose(paper.check_vector([1e200, -1e200], [0, 0]),
                               [2 ** -0.5, -2 ** -0.5])
    with pytest.raises(ValueError, match='overflows a float'):
        mesh.check_vector([1.7e308, 0], [1.7e308, 0])


def test_procedures_do_not_import_rclpy():
    modules = ('acquisition', 'bringup', 'calibration', 'planning', 'products', 'program',
               'simulated', 'verification')
    code = ''.join(f'import mvm_orchestrator.{m}; ' for m in modules)
    code += "import sys; print('rclpy' in sys.modules)"
    check = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                           timeout=120)
    assert check.stdout.strip() == 'False', check.stderr


def test_a_saved_model_is_read_back_and_a_bad_file_is_refused(tmp_path) -> None:
    from mvm_orchestrator.bringup import load_model, save_model
    from photonic_mesh.profiles import PAPER
    chip = Chip.mesh(4, 'clements', PAPER, np.random.default_rng(5))
    model = chip.passive_truth()
    path = tmp_path / 'model.json'
    assert load_model('', chip.layout) is None and load_model(str(path), chip.layout) is None
    save_model(str(path), model, 10, 20)
    back = load_model(str(path), chip.layout)
    assert back is not None and np.array_equal(back.coupler_errors, model.coupler_errors)
    assert not list(tmp_path.glob('.*.tmp'))
    with pytest.raises(OrchestratorError, match='model.json: the model is of another mesh'):
        load_model(str(path), make_structure('mesh', 6, 'clements').layout)
    path.write_text('{"format": ')
    with pytest.raises(OrchestratorError, match='model.json: Expecting value'):
        load_model(str(path), chip.layout)


def random_inputs(n: int, count: int, seed: int) -> list[np.ndarray]:
    x = np.random.default_rng(seed).standard_normal((count, n, 2)) @ [1, 1j]
    return [v / np.linalg.norm(v) for v in x]


def test_a_simulated_experiment_programs_an_ideal_chip_exactly():
    from scipy.stats import unitary_group
    chip = Chip.mesh(4, 'clements', IDEAL, np.random.default_rng(3))
    target = unitary_group.rvs(4, random_state=3)
    result = run_experiment(chip, target, random_inputs(4, 3, 0), lock_average=1)
    assert result.true_fidelity_free_output_phases > 1 - 1e-9
    assert result.outcome.estimated_fidelity > 1 - 1e-6
    assert result.errors.power_bits > 20 and result.errors.phase_bits > 20


def test_a_program_acquired_by_columns_stays_held_on_the_calibration_vector():
    """Columns, receiver calibration, screen rounds, verify and products, the mesh held."""
    from scipy.stats import unitary_group
    import mvm_orchestrator.acquisition as acquisition
    chip = Chip.mesh(4, 'clements', IDEAL, np.random.default_rng(3))
    target = unitary_group.rvs(4, random_state=3)
    calls, lock_by_columns = [], acquisition.lock_by_columns

    async def counted(graph, *args):
        calls.append(args[1].edge_margin)
        return await lock_by_columns(graph, *args)
    acquisition.lock_by_columns = counted
    try:
        result = run_experiment(chip, target, random_inputs(4, 3, 0),
                                {'acquisition': 'columns'}, lock_average=1)
    finally:
        acquisition.lock_by_columns = lock_by_columns
    # The program's acquisition moves heaters off the edges; its relocks do not.
    assert calls[0] > 0 and len(calls) > 1 and not any(calls[1:])
    assert result.true_fidelity_free_output_phases > 1 - 1e-9
    assert result.outcome.estimated_fidelity > 1 - 1e-6
    assert result.outcome.acquisition_passes >= 2
    assert result.errors.power_bits > 20 and result.errors.phase_bits > 20


def test_the_simulated_monitor_reads_the_loops_as_they_are_now():
    """``MeshMonitor.states`` is kept up to date; a procedure may hold on to it."""
    chip = Chip.mesh(4, 'clements', IDEAL, np.random.default_rng(3))
    graph = SimulatedGraph(chip)
    states, section = graph.monitor.states, graph.mesh_sections[0]
    asyncio.run(graph.set_powers({section: 0.03}))
    asyncio.run(graph.samples(1))
    assert states[section].heater_power_w == 0.03
    assert states[section].sample == graph.monitor.latest_sample
    assert len(states) == len(graph.index) and section in states


def test_the_screens_refinement_takes_out_each_receivers_mean_phase_error():
    """The mesh is planned for its couplers but not its arms' 0.3 dB imbalance.

    Locked on one flat input, the screen leaves each receiver with that
    input's share of the mesh's error (0.16 rad here); moved by the bias the
    verify probes measure, the mean error over many other inputs shrinks.
    """
    from scipy.stats import unitary_group
    from photonic_mesh.mvm import combined_errors
    from mvm_orchestrator.calibration import calibrate_receivers, lock_screen
    from mvm_orchestrator.products import multiply
    from mvm_orchestrator.program import Programmed
    from mvm_orchestrator.verification import verify_mesh
    from dataclasses import replace
    chip = Chip.mesh(4, 'clements', IDEAL.with_changes(coupler_error_rad=0.03,
                                                       arm_imbalance_db=0.3),
                     np.random.default_rng(4))
    truth = chip.passive_truth()
    couplers_only = replace(truth, arm_transmission=np.ones_like(truth.arm_transmission))
    target = unitary_group.rvs(4, random_state=4)
    graph = SimulatedGraph(chip, lock_average=1)
    planner = Planner(chip.structure, 'mesh')
    phases, plan = planner.plan(target, 'clements', 0, couplers_only)
    inputs = random_inputs(4, 200, 1)

    async def mean_errors(offsets, screen):
        # Weighted as phase_bias weighs: a faint pair's phase error is mostly its faintness.
        programmed = Programmed(target, phases, plan, offsets, graph.loop.ticks, screen, 0)
        results = [(await multiply(graph, programmed, x, 1))[0] for x in inputs]
        errors = combined_errors(results).phase_errors.reshape(len(inputs), -1)
        y = np.array([r.expected for r in results])
        weight = np.abs(y[:, :-1] * y[:, 1:])
        return np.angle(np.sum(weight * np.exp(1j * errors), axis=0))

    async def run():
        await graph.ensure_dark()
        await graph.lock(plan, 10.0)
        offsets = (await calibrate_receivers(graph, phases, plan, (), couplers_only)).offsets
        screen = await lock_screen(graph, target, plan, (), offsets)
        before = await mean_errors(offsets, screen)
        probed = await verify_mesh(graph, target, 0, 1)
        bias = probed.bias(target, offsets)
        refined = await lock_screen(graph, target, plan, (), offsets, screen, bias)
        after = await mean_errors(offsets, refined)
        left = (await verify_mesh(graph, target, 0, 1)).bias(target, offsets)
        return before, bias, after, left
    before, bias, after, left = asyncio.run(run())
    assert np.max(np.abs(before)) > 0.02                 # the error the test is about
    # The probes see it (up to what 200 inputs' own errors average to).
    assert np.allclose(bias, before, atol=0.01)
    assert np.max(np.abs(left)) < 1e-3                    # on the same input, moved exactly
    assert np.max(np.abs(after)) < np.max(np.abs(before)) / 5


def _planned_off_model(n: int, seed: int, unknown: str):
    """Plan a noiseless chip on its truth but for its arms' 0.3 dB imbalance or its detectors.

    ``unknown`` is 'arm_transmission' or 'detector_gain' (2 % spread): the
    model the plan uses has them nominal.
    """
    from dataclasses import replace
    from scipy.stats import unitary_group
    chip = Chip.mesh(n, 'clements', IDEAL.with_changes(
        coupler_error_rad=0.03, arm_imbalance_db=0.3,
        responsivity_spread=0.02 if unknown == 'detector_gain' else 0.0),
        np.random.default_rng(seed))
    truth = chip.passive_truth()
    model = replace(truth, **{unknown: np.ones_like(getattr(truth, unknown))})
    target = unitary_group.rvs(n, random_state=seed)
    planner = Planner(chip.structure, 'mesh')
    phases, plan = planner.plan(target, 'clements', 0, model)
    return chip, target, planner, phases, plan


def _program(graph, planner, target, phases, plan):
    from mvm_orchestrator.program import program_mesh
    return asyncio.run(program_mesh(graph, planner, target, phases, plan, 10.0, None,
                                    lambda: None))


def test_refinement_brings_the_mesh_to_the_planned_phases():
    """A refinement moves the targets for what verify measured, so the mesh lands on its plan.

    Planned on the true optics but nominal detectors, the loops lock the
    mesh off its plan; refined, it realises what the planned phases do on the
    true chip (an oracle only the test has).
    """
    results = {}
    for passes in (0, 2):
        chip, target, planner, phases, plan = _planned_off_model(4, 4, 'detector_gain')
        graph = SimulatedGraph(chip, {'refine_passes': passes}, lock_average=1)
        outcome = _program(graph, planner, target, phases, plan)
        truth = fidelity_free_output_phases(target, chip.truth().unitary)
        results[passes] = outcome, truth
    planned = fidelity_free_output_phases(
        target, model_unitary(chip.passive_truth(), phases.theta, phases.phi))
    (plain, plain_truth), (refined, refined_truth) = results[0], results[2]
    assert planned - plain_truth > 2e-3                        # the error the test is about
    assert refined.refinements_kept >= 1
    assert list(refined.measured_fidelities[:2]) == sorted(refined.measured_fidelities[:2])
    assert abs(planned - refined_truth) < 0.02 * (planned - plain_truth)
    assert refined.programmed.plan is not plain.programmed.plan
    assert refined.programmed.phases is phases                 # the plan's phases stay


def test_no_refinement_runs_once_the_fidelity_measured_reaches_refine_below():
    """On a noiseless chip planned on its truth the verify step leaves nothing to refine."""
    from scipy.stats import unitary_group
    samples = {}
    for enough in (0.99999, 1.0):
        chip = Chip.mesh(4, 'clements', IDEAL, np.random.default_rng(6))
        target = unitary_group.rvs(4, random_state=6)
        planner = Planner(chip.structure, 'mesh')
        phases, plan = planner.plan(target, 'clements', 0, chip.passive_truth())
        graph = SimulatedGraph(chip, {'refine_passes': 2, 'refine_below': enough},
                               lock_average=1)
        outcome = _program(graph, planner, target, phases, plan)
        samples[enough] = graph.monitor.latest_sample
        if enough < 1.0:
            assert len(outcome.measured_fidelities) == 1
            assert outcome.measured_fidelities[0] > 1.0 - 1e-9
            assert outcome.refinement_note.startswith(
                'refinement pass 1 not needed: fidelity measured 1.000000 >= refine_below')
        else:
            assert len(outcome.measured_fidelities) >= 2 and outcome.refinement_note == ''
    assert samples[0.99999] < samples[1.0]


def test_a_refinement_that_measures_worse_is_undone(monkeypatch):
    import mvm_orchestrator.program as program
    chip, target, planner, phases, plan = _planned_off_model(4, 5, 'detector_gain')
    graph = SimulatedGraph(chip, {'refine_passes': 3}, lock_average=1)
    real_verify = program.verify_mesh
    calls = []

    async def worse_each_time(*args, **kwargs):
        probed = await real_verify(*args, **kwargs)
        calls.append(args[-1] if len(args) > 5 else 0)
        fake = replace(probed.verification, fidelity=0.99 - 0.01 * len(calls))
        return replace(probed, verification=fake)

    from dataclasses import replace
    monkeypatch.setattr(program, 'verify_mesh', worse_each_time)
    outcome = _program(graph, planner, target, phases, plan)
    assert outcome.refinements_kept == 0
    assert outcome.measured_fidelities == pytest.approx((0.98, 0.97))
    assert outcome.programmed.plan is plan and outcome.programmed.phases is phases
    # Back on the first plan's targets, locked.
    bank = graph.loop.bank
    for t in plan.targets:
        assert bank.target[graph.index[t.section_id]] == pytest.approx(t.target_pr)


def test_a_refinement_that_does_not_lock_is_undone_and_the_program_stands(monkeypatch):
    import mvm_orchestrator.program as program
    chip, target, planner, phases, plan = _planned_off_model(4, 5, 'detector_gain')
    graph = SimulatedGraph(chip, {'refine_passes': 2}, lock_average=1)
    real_relock = program.relock
    calls = []

    async def first_fails(*args, **kwargs):
        calls.append(args[1])
        if len(calls) == 1:
            raise OrchestratorError('locking column 1 (pass 1): not within 10 s')
        return await real_relock(*args, **kwargs)

    monkeypatch.setattr(program, 'relock', first_fails)
    outcome = _program(graph, planner, target, phases, plan)
    assert len(calls) == 2 and calls[0] is not plan and calls[1] is plan
    assert outcome.refinements_kept == 0 and len(outcome.measured_fidelities) == 1
    assert outcome.refinement_note == ('refinement pass 1 undone: locking column 1 '
                                       '(pass 1): not within 10 s')
    assert outcome.programmed.plan is plan
    bank = graph.loop.bank
    for t in plan.targets:
        assert bank.target[graph.index[t.section_id]] == pytest.approx(t.target_pr)


def test_the_screen_moves_from_its_reading_through_the_fitted_receivers():
    """After verify the receivers are read through their fit, whose phases bend differently.

    The screen's move for the probes' bias starts from what the receivers
    read on its input in that reading, not from its goal in Eq. 4's: fresh
    probes then find no bias left, and the estimate keeps the output phases.
    """
    from mvm_orchestrator.calibration import SCREEN_TOLERANCE_RAD
    from mvm_orchestrator.verification import verify_mesh
    chip, target, planner, phases, plan = _planned_off_model(4, 6, 'arm_transmission')
    chip = Chip.mesh(4, 'clements', chip.profile.with_changes(
        receiver_imbalance=0.05, receiver_quadrature_error_rad=0.15), np.random.default_rng(6))
    graph = SimulatedGraph(chip, {'fitted_receivers': True}, lock_average=1)
    outcome = _program(graph, planner, target, phases, plan)
    assert np.max(np.abs(outcome.programmed.screen.bias)) > 0.01   # a move was made
    fresh = asyncio.run(verify_mesh(graph, target, 0, 1, None, 3))
    left = fresh.bias(target, outcome.programmed.receiver_offsets)
    assert np.max(np.abs(left)) < SCREEN_TOLERANCE_RAD     # 0.12 rad from the old goal
    assert outcome.estimated_fidelity == pytest.approx(
        outcome.estimated_fidelity_free_output_phases, abs=1e-3)


def test_the_receivers_are_calibrated_on_a_flat_output_of_the_held_mesh():
    """No receiver reads next to a faint output, whose phase the model's error moves most."""
    from scipy.stats import unitary_group
    from mvm_orchestrator.calibration import calibrate_receivers
    chip = Chip.mesh(6, 'clements', IDEAL, np.random.default_rng(8))
    target = unitary_group.rvs(6, random_state=8)
    graph = SimulatedGraph(chip, lock_average=1)
    planner = Planner(chip.structure, 'mesh')
    phases, plan = planner.plan(target, 'clements', 0, None)

    async def run():
        await graph.ensure_dark()
        await graph.lock(plan, 10.0)
        return await calibrate_receivers(graph, phases, plan, (), None)
    calibration = asyncio.run(run())
    outputs = calibration.reading.outputs_a - graph.monitor.dark()[0]
    assert np.ptp(outputs) < 1e-6 * np.mean(outputs)
    # The calibration vector's outputs are far from flat: the case the test is about.
    assert np.ptp(np.abs(target @ plan.calibration_vector)) > 0.1
    # The mesh is locked on the calibration vector again (the ideal experiment
    # above shows the offsets exact).
    assert graph.loop.bank.locked[[graph.index[s] for s in graph.mesh_sections]].all()
