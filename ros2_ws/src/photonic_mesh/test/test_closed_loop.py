"""Closed-loop tests: the paper's 2x2 experiments and seeded mesh locks."""

import numpy as np
import pytest
from scipy.stats import unitary_group

from photonic_mesh.chip import Chip
from photonic_mesh.closed_loop import ClosedLoop, lock_mesh
from photonic_mesh.control import ControllerConfig
from photonic_mesh.metrics import fidelity
from photonic_mesh.mzi import mzi_transfer
from photonic_mesh.profiles import IDEAL, PAPER

PAPER_GATE = mzi_transfer(0.15 * np.pi, 1.8 * np.pi)


def lock_paper_gate(profile, seed, phi_slope=1, law='sine'):
    rng = np.random.default_rng(seed)
    chip = Chip.paper(profile, rng)
    config = ControllerConfig(law=law, lock_average=1 if profile is IDEAL else 10)
    loop = ClosedLoop(chip, config)
    loop.set_plan({'gen_r0_psi': (0.5, 1), 'mzi_c0_r0_phi': (0.2061, phi_slope),
                   'mzi_c0_r0_theta': (0.6836, 1)})
    loop.set_powers(rng.uniform(0, config.p_max_w, len(chip.sections)))
    ticks = loop.run_until_locked(3000)
    for _ in range(50):
        loop.tick()
    return chip, loop, ticks


def heater_phase(chip, heater_id):
    return np.mod(chip.truth().heater_phases[chip.heater_ids.index(heater_id)], 2 * np.pi)


@pytest.mark.parametrize('law', ['sine', 'integral'])
@pytest.mark.parametrize('seed', [0, 1, 2])
def test_paper_gate_locks_to_eq6_from_random_heaters(seed, law):
    chip, loop, ticks = lock_paper_gate(IDEAL, seed, law=law)
    assert ticks is not None
    assert np.max(np.abs(loop.last_pr - loop.bank.target)) < 1e-3
    assert heater_phase(chip, 'mzi_c0_r0_phi') == pytest.approx(1.8 * np.pi, abs=5e-3)
    assert heater_phase(chip, 'mzi_c0_r0_theta') == pytest.approx(0.15 * np.pi, abs=5e-3)
    np.testing.assert_allclose(chip.truth().unitary, PAPER_GATE, atol=2e-3)


def test_wrong_branch_lands_on_phi_1_2_pi_and_another_matrix():
    chip, loop, ticks = lock_paper_gate(IDEAL, 3, phi_slope=-1)
    assert ticks is not None
    assert heater_phase(chip, 'mzi_c0_r0_phi') == pytest.approx(1.2 * np.pi, abs=5e-3)
    assert fidelity(PAPER_GATE, chip.truth().unitary) < 0.5


def test_paper_gate_locks_with_paper_noise():
    chip, loop, ticks = lock_paper_gate(PAPER, 4)
    assert ticks is not None
    # Coupler splitting errors (10 mrad) keep the matrix from Eq. 6 exactly.
    assert fidelity(PAPER_GATE, chip.truth().unitary) > 0.99


@pytest.mark.parametrize('law', ['sine', 'integral'])
def test_seeded_4x4_ideal_locks_exactly(law):
    target = unitary_group.rvs(4, random_state=11)
    chip = Chip.mesh(4, 'clements', IDEAL, np.random.default_rng(11))
    result = lock_mesh(target, chip, ControllerConfig(law=law), np.random.default_rng(11))
    assert result.ticks_to_lock is not None and result.ticks_to_lock < 300
    assert result.fidelity_free_output_phases > 1 - 1e-6


def test_reck_mesh_locks_too():
    target = unitary_group.rvs(4, random_state=12)
    chip = Chip.mesh(4, 'reck', IDEAL, np.random.default_rng(12))
    result = lock_mesh(target, chip, ControllerConfig(), np.random.default_rng(12))
    assert result.ticks_to_lock is not None
    assert result.fidelity_free_output_phases > 1 - 1e-6


def test_seeded_8x8_locks_with_the_paper_profile():
    target = unitary_group.rvs(8, random_state=1)
    config = ControllerConfig(lock_average=10)
    chip = Chip.mesh(8, 'clements', PAPER, np.random.default_rng(1001))
    result = lock_mesh(target, chip, config, np.random.default_rng(1), extra_ticks=200)
    assert result.ticks_to_lock is not None
    assert result.max_pr_error < 5e-3
    assert result.fidelity_free_output_phases > 0.99
    # The limiting term is the couplers: without splitting errors the same
    # noisy chip reaches the goal.
    chip = Chip.mesh(8, 'clements', PAPER.with_changes(coupler_error_rad=0.0),
                     np.random.default_rng(1001))
    ideal_couplers = lock_mesh(target, chip, config, np.random.default_rng(1), extra_ticks=200)
    assert ideal_couplers.ticks_to_lock is not None
    assert ideal_couplers.fidelity_free_output_phases > 0.999


def test_lockstep_is_repeatable():
    def run():
        target = unitary_group.rvs(4, random_state=5)
        chip = Chip.mesh(4, 'clements', PAPER, np.random.default_rng(5))
        config = ControllerConfig(lock_average=10)
        result = lock_mesh(target, chip, config, np.random.default_rng(6), extra_ticks=20)
        return result.ticks_to_lock, chip.truth().heater_powers_w
    first, second = run(), run()
    assert first[0] == second[0]
    np.testing.assert_array_equal(first[1], second[1])


def test_plan_must_cover_every_section():
    chip = Chip.paper(IDEAL, np.random.default_rng(0))
    loop = ClosedLoop(chip, ControllerConfig())
    with pytest.raises(ValueError, match='no target for sections'):
        loop.set_plan({'gen_r0_psi': (0.5, 1)})
