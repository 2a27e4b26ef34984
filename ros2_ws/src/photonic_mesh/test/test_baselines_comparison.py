"""The comparison's procedure: both methods on one seeded chip, a drift, a re-lock."""

import numpy as np

from photonic_mesh.baselines.comparison import hold, run_closed_loop, run_lut, run_optimiser
from photonic_mesh.chip import Chip
from photonic_mesh.profiles import IDEAL, PAPER

# Crosstalk off: the table's blind spot is test_baselines_lut's; here the drift's.
PROFILE = PAPER.with_changes(crosstalk_nearest=0.0)


def test_the_closed_loop_re_locks_after_the_drift_and_the_table_cannot():
    closed = run_closed_loop(4, PROFILE, seed=5, drift_s=3600.0)
    table = run_lut(4, PROFILE, seed=5, drift_s=3600.0)
    # The same chip, target and bring-up for both.
    assert closed.bring_up_samples == table.bring_up_samples > 0
    for run in (closed, table):
        assert run.fidelity_programmed > 0.999
        assert run.fidelity_drifted < run.fidelity_programmed - 5e-4
    assert closed.locked and closed.reprogram_samples > 0
    assert closed.fidelity_reprogrammed > closed.fidelity_drifted + 5e-4
    assert closed.fidelity_reprogrammed > 0.999
    assert table.reprogram_samples == 0 and table.fidelity_reprogrammed == table.fidelity_drifted
    assert closed.samples == (closed.bring_up_samples + closed.calibration_samples
                              + closed.program_samples + closed.reprogram_samples)
    # The products follow the fidelity: the drift costs bits, the re-lock wins them back.
    for power_bits, phase_bits in (closed.bits_programmed, closed.bits_reprogrammed,
                                   table.bits_programmed):
        assert power_bits > 6 and phase_bits > 5
    assert closed.bits_drifted[1] < closed.bits_programmed[1]
    assert table.bits_reprogrammed == table.bits_drifted


def test_hold_drifts_by_the_profile_s_random_walk_whatever_the_step():
    """An hour in steps of 1 s or 10 s: the offsets' spread is 1 mrad/sqrt(s) x 60 s^0.5."""
    profile = IDEAL.with_changes(drift_rad_per_sqrt_s=1e-3)
    for step_s in (1.0, 10.0):
        chip = Chip.mesh(8, 'clements', profile, np.random.default_rng(7))
        volts = np.zeros(len(chip.heaters))
        chip.step(volts, 1e-3)
        before = chip.heater_phases
        hold(chip, volts, 3600.0, step_s=step_s)
        moved = chip.heater_phases - before
        assert 0.04 < np.std(moved) < 0.08, step_s


def test_the_optimiser_runs_again_after_the_drift_at_its_cost_in_samples():
    optimised = run_optimiser(4, PROFILE, seed=5, max_iterations=3)
    assert optimised.fidelity_programmed > 0.999
    assert optimised.reprogram_samples > 0
    assert optimised.fidelity_reprogrammed > optimised.fidelity_drifted + 5e-4
