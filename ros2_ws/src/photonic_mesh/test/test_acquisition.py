"""Column-by-column acquisition: per-column calibration vectors and the staged lock."""

import numpy as np
import pytest
from scipy.stats import unitary_group

from photonic_mesh.acquisition import (ColumnAcquisition, column_plans, off_edges,
                                       weakest_stage_slope)
from photonic_mesh.chip import Chip
from photonic_mesh.closed_loop import acquire_by_columns, ClosedLoop, controller_config, lock_mesh
from photonic_mesh.correction import PassiveModel, fit_phases
from photonic_mesh.mesh import decompose, mesh_layout, propagate
from photonic_mesh.metrics import fidelity_free_output_phases
from photonic_mesh.profiles import IDEAL, PAPER


@pytest.mark.parametrize('n_modes', [4, 8])
def test_each_column_s_vector_lights_its_mzis_evenly_and_steeply(n_modes):
    target = unitary_group.rvs(n_modes, random_state=n_modes)
    phases = decompose(target)
    plans = column_plans(phases, PassiveModel.ideal(mesh_layout(n_modes)))
    layout = phases.layout
    assert len(plans) == layout.n_columns
    for column, (plan, group) in enumerate(zip(plans, layout.column_groups)):
        fields = propagate(phases, plan.calibration_vector)
        # Every MZI of the stage's column gets 2/N of the light ...
        power = np.abs(fields.a1[group]) ** 2 + np.abs(fields.a2[group]) ** 2
        np.testing.assert_allclose(power, 2 / n_modes, rtol=1e-9)
        # ... and both its sections lock on a steep slope (0.5 is the most).
        slopes = [plan.targets[2 * s + k].observability for s in group for k in (0, 1)]
        assert min(slopes) > 0.3, f'column {column}'


def test_a_single_vector_cannot_do_what_the_column_vectors_do():
    """At N = 16 one calibration vector leaves some section almost blind."""
    from photonic_mesh.programming import choose_calibration_vector
    target = unitary_group.rvs(16, random_state=3)
    phases = decompose(target)
    single = choose_calibration_vector(phases, np.random.default_rng(0), n_random=200,
                                       n_refine=1).min_observability
    plans = column_plans(phases, PassiveModel.ideal(mesh_layout(16)))
    staged = weakest_stage_slope(plans, phases.layout)
    assert single < 0.1 < 0.3 < staged


def test_the_acquisition_rejects_bad_settings():
    with pytest.raises(ValueError, match='lock_samples'):
        ColumnAcquisition(lock_samples=0)
    with pytest.raises(ValueError, match='settle_rad'):
        ColumnAcquisition(settle_rad=0.0)
    with pytest.raises(ValueError, match='edge_margin'):
        ColumnAcquisition(edge_margin=0.5)


def test_ideal_chip_locks_column_by_column_to_the_target():
    target = unitary_group.rvs(6, random_state=5)
    chip = Chip.mesh(6, 'clements', IDEAL, np.random.default_rng(5))
    result = lock_mesh(target, chip, controller_config(IDEAL), np.random.default_rng(6),
                       acquisition=ColumnAcquisition())
    assert result.ticks_to_lock is not None
    # Nothing to settle on a chip without crosstalk: the second pass confirms.
    assert result.acquisition_passes == 2
    assert result.fidelity_free_output_phases > 1 - 1e-6


def test_paper_16x16_locks_where_one_vector_does_not():
    """The issue's case: N = 16 on the paper profile (true passive model, for the test only)."""
    target = unitary_group.rvs(16, random_state=41)
    config = controller_config(PAPER, lock_average=10)
    results = {}
    for name, acquisition in (('global', None), ('columns', ColumnAcquisition())):
        chip = Chip.mesh(16, 'clements', PAPER, np.random.default_rng(41))
        results[name] = lock_mesh(target, chip, config, np.random.default_rng(42),
                                  max_ticks=500, passive=chip.passive_truth(),
                                  acquisition=acquisition)
    staged = results['columns']
    assert staged.ticks_to_lock is not None and staged.ticks_to_lock <= 500
    assert staged.fidelity_free_output_phases > 0.995
    assert results['global'].fidelity_free_output_phases < staged.fidelity_free_output_phases
    # The loops get within 1e-3 of what the passive model itself allows.
    model_fidelity = fit_phases(target, chip.passive_truth()).model_fidelity
    assert staged.fidelity_free_output_phases > model_fidelity - 1e-3


def test_a_pass_follows_the_move_off_the_range_edges():
    """A heater moved a nominal period off an edge is off by its efficiency's error.

    Acquired again from a locked state (near 0 W, without edge moves), the
    first pass only locks again, and then moves heaters off the edges by
    nominal periods, which are not the heaters' own: another pass corrects
    them before the acquisition ends, whatever its reading weights.
    """
    profile = IDEAL.with_changes(efficiency_spread=0.1)
    chip = Chip.mesh(6, 'clements', profile, np.random.default_rng(7))
    target = unitary_group.rvs(6, random_state=7)
    plans = column_plans(decompose(target, 'clements'), PassiveModel.ideal(chip.layout))
    settings = ColumnAcquisition(edge_margin=0.0)
    loop = ClosedLoop(chip, settings.loop_config(controller_config(profile)))
    loop.set_powers(np.full(len(chip.sections), 0.01))
    assert acquire_by_columns(loop, plans, settings).locked
    config, edges = loop.bank.config, ColumnAcquisition()
    locked = loop.bank.power.copy()
    near = off_edges(locked, config.power_per_2pi_w, config.p_max_w, edges.edge_margin)
    assert np.any(near != locked)                           # the case the test is about
    result = acquire_by_columns(loop, plans, edges)
    assert result.locked and result.passes >= 2
    assert fidelity_free_output_phases(target, chip.truth().unitary) > 1 - 1e-6
