"""Tests of the section control laws on sinusoidal plants, and of their measurements."""

import numpy as np
import pytest
from hypothesis import assume, given, settings, strategies as st

from photonic_mesh.structure import SectionWiring
from photonic_mesh.control import ControllerConfig, SectionBank, wrap_power
from photonic_mesh.measurement import Measurement

PERIOD = 50e-3
DT = 1e-3


def run_plant(config, target, slope, offset, amplitude=0.5, center=0.5, start_power=0.05,
              efficiency_error=0.0, samples=400, drift_per_sample=0.0):
    """Close one loop around ``PR = center + A sin(offset + eta P)``; return history."""
    bank = SectionBank(config, 1)
    bank.set_targets([target], [slope])
    bank.power[:] = start_power
    eta = 2 * np.pi / PERIOD * (1 + efficiency_error)
    prs, powers = [], []
    for k in range(samples):
        phase = offset + drift_per_sample * k + eta * bank.power[0]
        pr = center + amplitude * np.sin(phase)
        prs.append(pr)
        powers.append(bank.update([pr], [amplitude], DT)[0])
    return np.array(prs), np.array(powers), bank, eta


def final_phase_slope(offset, eta, power, amplitude=0.5):
    return amplitude * np.cos(offset + eta * power)


@pytest.mark.parametrize('law', ['integral', 'sine'])
@settings(max_examples=40, deadline=None)
@given(target=st.floats(0.1, 0.9), slope=st.sampled_from([1, -1]),
       offset=st.floats(0, 2 * np.pi), start=st.floats(0.0, 0.2))
def test_loop_locks_on_the_wanted_slope_from_anywhere(law, target, slope, offset, start):
    # The other slope's solution is an equilibrium too, an unstable one: a
    # start exactly on it (error 0) never moves in a noise-free plant, and
    # any offset from it grows (test_wrong_branch_point_repels).
    eta = 2 * np.pi / PERIOD
    start_phase = offset + eta * start
    wrong = (0.5 + 0.5 * np.sin(start_phase) - target, -slope * np.cos(start_phase))
    assume(not (abs(wrong[0]) < 1e-9 and wrong[1] > 0))
    config = ControllerConfig(law=law)
    prs, powers, bank, eta = run_plant(config, target, slope, offset, start_power=start,
                                       samples=600 if law == 'integral' else 100)
    assert abs(prs[-1] - target) < 1e-3
    assert bank.locked[0]
    assert np.sign(final_phase_slope(offset, eta, powers[-1])) == slope
    assert 0 <= powers[-1] <= config.p_max_w


def test_sine_law_is_deadbeat_on_the_right_branch_and_robust_to_efficiency_error():
    config = ControllerConfig(law='sine', sine_gain=1.0, locked_sine_gain=1.0)
    # Start on the right branch close to the target: one step lands on it.
    offset = np.arcsin(0.2 / 0.5) - 2 * np.pi / PERIOD * 0.05 - 0.3
    prs, _, _, _ = run_plant(config, 0.7, 1, offset, samples=3)
    assert abs(prs[1] - 0.7) < 1e-9
    # 30 % efficiency error still converges (it scales the loop gain).
    prs, _, _, _ = run_plant(ControllerConfig(law='sine'), 0.7, 1, offset, samples=60,
                             efficiency_error=0.3)
    assert abs(prs[-1] - 0.7) < 1e-6


def test_wrong_branch_point_repels():
    """Starting exactly on the wrong-slope solution, the loop leaves it for the right one."""
    for law in ('integral', 'sine'):
        config = ControllerConfig(law=law)
        eta = 2 * np.pi / PERIOD
        start = 0.05
        # Place the start 1e-6 rad beside the slope -1 solution of PR = 0.7.
        wrong_phase = np.pi - np.arcsin(0.4) + 1e-6
        offset = wrong_phase - eta * start
        prs, powers, _, _ = run_plant(config, 0.7, 1, offset, start_power=start, samples=800)
        assert abs(prs[-1] - 0.7) < 1e-3
        assert final_phase_slope(offset, eta, powers[-1]) > 0


def test_range_handling_moves_by_a_period_instead_of_sitting_on_a_rail():
    config = ControllerConfig(law='sine')
    # A steady drift pushes the solution through the top of the heater range.
    prs, powers, _, _ = run_plant(config, 0.5, 1, 0.0, start_power=0.19, samples=3000,
                                  drift_per_sample=-2e-3)
    assert np.all((powers >= 0) & (powers <= config.p_max_w))
    jumps = np.flatnonzero(np.diff(powers) < -0.5 * PERIOD)
    assert jumps.size >= 1
    settled = np.abs(prs[-500:] - 0.5)
    assert settled.max() < 2e-3


@settings(max_examples=200, deadline=None)
@given(power=st.floats(-1.0, 1.0))
def test_wrap_power_stays_in_range_and_moves_by_whole_periods(power):
    wrapped = float(wrap_power(power, 0.2, PERIOD))
    assert 0 <= wrapped <= 0.2
    assert abs((wrapped - power) / PERIOD - round((wrapped - power) / PERIOD)) < 1e-9


def test_unreachable_target_saturates_at_the_extremum_instead_of_spinning():
    config = ControllerConfig(law='sine')
    # The sinusoid tops out at 0.5 + 0.45 (a coupler error shrank it), target 0.96.
    prs, powers, bank, _ = run_plant(config, 0.96, 1, 0.3, amplitude=0.45, samples=600)
    assert bank.saturated[0]
    assert bank.settled[0] and not bank.locked[0]
    assert prs[-100:].min() > 0.95 - 2e-4
    assert np.ptp(powers[-100:]) < 0.01 * PERIOD


def test_saturated_loop_resumes_when_the_target_becomes_reachable():
    config = ControllerConfig(law='sine')
    bank = SectionBank(config, 1)
    bank.set_targets([0.96], [1])
    bank.power[:] = 0.05
    eta = 2 * np.pi / PERIOD
    amplitude = 0.45
    for k in range(800):
        if k == 400:
            amplitude = 0.5  # upstream settled: the full range is back
        pr = 0.5 + amplitude * np.sin(0.3 + eta * bank.power[0])
        bank.update([pr], [amplitude], DT)
    assert not bank.saturated[0]
    assert bank.locked[0]


def test_inactive_sections_hold_their_command():
    config = ControllerConfig()
    bank = SectionBank(config, 2)
    bank.set_targets([0.3, 0.3], [1, 1])
    bank.power[:] = 0.05
    bank.active[:] = [True, False]
    powers = bank.update([0.6, 0.6], [0.5, 0.5], DT)
    assert powers[1] == 0.05 and powers[0] != 0.05


def test_lock_averaging_ignores_zero_mean_noise():
    rng = np.random.default_rng(0)
    raw = SectionBank(ControllerConfig(law='integral', lock_average=1), 1)
    averaged = SectionBank(ControllerConfig(law='integral', lock_average=16), 1)
    for bank in (raw, averaged):
        bank.set_targets([0.5], [1])
        bank.active[:] = False
    for _ in range(200):
        noisy = 0.5 + 1.5e-3 * rng.standard_normal()
        raw.update([noisy], [0.5], DT)
        averaged.update([noisy], [0.5], DT)
    assert averaged.locked[0] and not raw.locked[0]


@pytest.mark.parametrize('kwargs, message', [
    ({'law': 'pid'}, 'unknown control law'),
    ({'sine_gain': 2.5}, 'unstable'),
    ({'integral_gain': 0.0}, 'positive'),
    ({'tolerance': 0.0}, 'tolerance'),
    ({'p_max_w': 0.06}, 'two periods'),
])
def test_config_rejects_bad_values(kwargs, message):
    with pytest.raises(ValueError, match=message):
        ControllerConfig(**kwargs)


@pytest.mark.parametrize('target, slope, message', [
    ([1.2], [1], 'lie in'), ([np.nan], [1], 'lie in'), ([0.5], [0], 'slope'),
    ([0.5, 0.5], [1, 1], 'expected 1'),
])
def test_set_targets_rejects_bad_values(target, slope, message):
    with pytest.raises(ValueError, match=message):
        SectionBank(ControllerConfig(), 1).set_targets(target, slope)


def test_measurement_computes_ratios_and_amplitudes_from_own_and_upstream_detectors():
    wiring = (
        SectionWiring('gen_r0_psi', 'psi', 0, 0, (0, 1), ()),
        SectionWiring('mzi_c0_r0_phi', 'phi', 1, 2, (3, 4), (0, 1)),
        SectionWiring('mzi_c0_r0_theta', 'theta', 2, 3, (3, 4), (2, 3, 4)),
    )
    dark = np.full(5, 1e-12)
    powers = np.array([0.2, 0.8, 0.3, 0.6, 0.4])
    currents = 1e-9 * powers + dark
    pr, amplitude = Measurement(wiring)(currents, dark)
    np.testing.assert_allclose(pr, [0.2, 0.3, 0.6], rtol=1e-9)
    np.testing.assert_allclose(amplitude, [0.5, np.sqrt(0.2 * 0.8), np.sqrt(0.3 * 0.7)],
                               rtol=1e-9)
    dark_pr, dark_amplitude = Measurement(wiring)(dark, dark)
    np.testing.assert_array_equal(dark_pr, [0.5, 0.5, 0.5])
    np.testing.assert_array_equal(dark_amplitude[1:], [0.0, 0.0])


def run_lagged_plant(config, target, slope, offset, tau, latency, start_power=0.05,
                     samples=200):
    """One loop around a heater with time constant ``tau`` and ``latency`` samples' delay."""
    bank = SectionBank(config, 1)
    bank.set_targets([target], [slope])
    bank.power[:] = start_power
    eta = 2 * np.pi / PERIOD
    in_flight = [start_power] * latency
    heat, prs = start_power, []
    for _ in range(samples):
        pr = 0.5 + 0.5 * np.sin(offset + eta * heat)
        prs.append(pr)
        in_flight.append(bank.update([pr], [0.5], DT)[0])
        applied = in_flight.pop(0)
        heat += (applied - heat) * (-np.expm1(-DT / tau) if tau > 0 else 1.0)
    return np.array(prs), bank


def rings(error, visible=5e-4):
    """Ringing: once within 1e-2 for good, the error swings across zero more than once.

    Only swings past ``visible`` (half the lock tolerance) count: one
    overshoot that then decays, or a residue below the tolerance, is not
    ringing. (A start within 1e-2 on the wrong slope leaves it first.)
    """
    outside = np.flatnonzero(np.abs(error) >= 1e-2)
    settled = outside[-1] + 1 if outside.size else 0
    tail = error[settled:]
    signs = np.sign(tail[np.abs(tail) > visible])
    return int(np.count_nonzero(np.diff(signs))) > 1


@pytest.mark.parametrize('law', ['integral', 'sine'])
@settings(max_examples=30, deadline=None)
@given(target=st.floats(0.1, 0.9), slope=st.sampled_from([1, -1]),
       offset=st.floats(0, 2 * np.pi), start=st.floats(0.0, 0.2),
       tau=st.sampled_from([0.0, 0.3e-3, 1e-3]), latency=st.sampled_from([0, 1]),
       model_error=st.sampled_from([0.8, 1.0, 1.25]))
def test_lag_aware_step_locks_without_ringing(law, target, slope, offset, start, tau, latency,
                                              model_error):
    """A heater lag of up to a sample plus a sample of latency: locked, no ringing.

    The controller's model of the time constant may be 20-25 % off the plant's.
    """
    config = ControllerConfig(law=law, heater_time_constant_s=tau * model_error,
                              command_latency_samples=latency)
    samples = 800 if law == 'integral' else 200
    prs, bank = run_lagged_plant(config, target, slope, offset, tau, latency, start, samples)
    assert abs(prs[-1] - target) < 1e-3 and bank.locked[0]
    assert not rings(prs - target)


def test_a_lag_the_controller_does_not_know_makes_the_fast_law_ring():
    """Why the model is there: the plain sine step rings on 1 ms lag plus 1 sample latency."""
    unaware = ControllerConfig(law='sine')
    prs, _ = run_lagged_plant(unaware, 0.3, 1, 1.0, 1e-3, 1, samples=400)
    assert rings(prs - 0.3)
    aware = ControllerConfig(law='sine', heater_time_constant_s=1e-3, command_latency_samples=1)
    prs, bank = run_lagged_plant(aware, 0.3, 1, 1.0, 1e-3, 1, samples=100)
    assert not rings(prs - 0.3) and bank.locked[0]


def test_a_one_period_jump_waits_for_the_lagging_heater():
    """After a heater-range wrap the step waits until the heater has crossed the period."""
    config = ControllerConfig(law='sine', heater_time_constant_s=1e-3, command_latency_samples=1)
    # Start near the top of the range on a branch whose target lies above it: it must wrap.
    prs, bank = run_lagged_plant(config, 0.8, 1, 0.0, 1e-3, 1, start_power=0.199, samples=300)
    assert abs(prs[-1] - 0.8) < 1e-3 and bank.locked[0]


def test_pr_noise_predicts_the_spread_of_a_paper_chip_s_readings():
    from photonic_mesh.chip import Chip
    from photonic_mesh.closed_loop import measure_dark
    from photonic_mesh.profiles import PAPER
    chip = Chip.mesh(4, 'clements', PAPER.with_changes(drift_rad_per_sqrt_s=0.0,
                                                       temperature_drift_k_per_sqrt_s=0.0),
                     np.random.default_rng(9))
    chip.set_input_vector([0.7, 0.2, 0.5, 0.45])
    dark, dark_sigma = measure_dark(chip, 200, DT)
    volts = np.linspace(2, 8, len(chip.heaters))
    measurement = Measurement(chip.sections)
    readings = np.array([chip.step(volts, DT) for _ in range(2000)])
    prs = np.array([measurement(r, dark)[0] for r in readings])
    predicted = np.mean([measurement.pr_noise(r, dark, dark_sigma, DT) for r in readings[:50]],
                        axis=0)
    np.testing.assert_allclose(prs.std(axis=0), predicted, rtol=0.15)


def _noisy_plant(config, noise, samples, seed=0, target=0.3, with_noise=True):
    """Run a sine plant read with Gaussian PR noise; return its phases and the bank."""
    rng = np.random.default_rng(seed)
    bank = SectionBank(config, 1)
    bank.set_targets([target], [1])
    bank.power[:] = 0.05
    eta = 2 * np.pi / PERIOD
    phases = []
    for _ in range(samples):
        phase = 1.0 + eta * bank.power[0]
        phases.append(phase)
        pr = 0.5 + 0.5 * np.sin(phase) + noise * rng.standard_normal()
        bank.update([pr], [0.5], DT, [noise] if with_noise else None)
    return np.array(phases), bank


def test_a_noisy_section_averages_its_readings_instead_of_following_them():
    # Without the damping, which would also calm the plain loop's noise-driven flips.
    config = ControllerConfig(law='sine', lock_average=10, damping_floor=1.0)
    aware, bank = _noisy_plant(config, 5e-3, 1500)
    plain, _ = _noisy_plant(config, 5e-3, 1500, with_noise=False)
    # The right phase for PR 0.3 on the positive slope.
    wanted = np.arcsin(-0.4) - 1.0
    aware_jitter = np.std(np.angle(np.exp(1j * (aware[500:] - 1.0 - wanted))))
    plain_jitter = np.std(np.angle(np.exp(1j * (plain[500:] - 1.0 - wanted))))
    assert aware_jitter < 0.5 * plain_jitter
    # Locked by the noise-aware test: the mean of 10 readings is within 3 sigma of it.
    assert bank.locked[0]
    assert bank.lock_threshold[0] == pytest.approx(3 * 5e-3 / np.sqrt(10))


def test_the_noise_aware_gain_still_acquires_fast():
    config = ControllerConfig(law='sine')
    phases, bank = _noisy_plant(config, 1e-3, 40)
    wanted = np.arcsin(-0.4) - 1.0
    assert bank.locked[0]
    assert abs(np.angle(np.exp(1j * (phases[-1] - 1.0 - wanted)))) < 0.02


def test_noise_across_an_unreachable_target_neither_keeps_it_sweeping_nor_unsaturates_it():
    """A target just past the extremum, within the readings' noise of it.

    Single readings cross the target; the section still finds it
    unreachable and then holds at the extremum: it does not go back to
    sweeping on a noisy crossing (the sweep and its heater wraps disturb
    every section downstream).
    """
    rng = np.random.default_rng(3)
    config = ControllerConfig(law='sine', lock_average=10)
    bank = SectionBank(config, 1)
    bank.set_targets([0.015], [1])  # the plant's minimum is 0.02
    bank.power[:] = 0.02
    eta = 2 * np.pi / PERIOD
    saturated, prs = [], []
    for _ in range(1500):
        pr = 0.52 + 0.5 * np.sin(eta * bank.power[0])
        prs.append(pr)
        bank.update([pr + 4e-3 * rng.standard_normal()], [0.5], DT, [4e-3])
        saturated.append(bool(bank.saturated[0]))
    first = saturated.index(True)
    assert first < 500
    assert all(saturated[first:])
    assert np.mean(prs[first + 100:]) < 0.03


def test_a_target_just_past_the_top_settles_instead_of_circling():
    """PR(A) = 1 on a generator whose top is 0.9995 (Supplement 1's state with coupler errors).

    Passing within tolerance of the target on every lap must not restart the
    sweep: the loop finds the target unreachable and holds the top.
    """
    config = ControllerConfig(law='sine', lock_average=10)
    bank = SectionBank(config, 1)
    bank.set_targets([1.0], [1])
    bank.power[:] = 0.05
    eta = 2 * np.pi / PERIOD
    prs, settled = [], []
    for _ in range(2000):
        pr = 0.5 + 0.4995 * np.sin(eta * bank.power[0])
        prs.append(pr)
        bank.update([pr], [0.5], DT)
        settled.append(bool(bank.settled[0]))
    assert settled[-1] and all(settled[settled.index(True):])
    assert min(prs[-500:]) > 0.999


def _ticks_to_lock(config, offset, start=0.05, samples=100):
    prs, powers, bank, eta = run_plant(config, 0.7, 1, offset, start_power=start,
                                       samples=samples)
    within = np.abs(prs - 0.7) < 1e-3
    return int(np.argmax(within)) if within.any() else None, powers, eta


def test_a_branch_jump_goes_straight_to_the_wanted_slope():
    eta = 2 * np.pi / PERIOD
    # 0.02 rad beside the wrong-slope solution of PR = 0.7: the plain law
    # climbs over the extremum (error growing 1.9x a step) before it turns.
    offset = np.pi - np.arcsin(0.4) + 0.02 - eta * 0.05
    plain, _, _ = _ticks_to_lock(ControllerConfig(law='sine'), offset)
    jumping, powers, _ = _ticks_to_lock(ControllerConfig(law='sine', branch_jump=True), offset)
    assert jumping is not None and plain is not None
    assert jumping <= plain - 3
    assert final_phase_slope(offset, eta, powers[-1]) > 0


@settings(max_examples=30, deadline=None)
@given(offset=st.floats(0, 2 * np.pi), start=st.floats(0.0, 0.2))
def test_branch_jumps_lock_on_the_wanted_slope_from_anywhere(offset, start):
    eta = 2 * np.pi / PERIOD
    start_phase = offset + eta * start
    assume(abs(0.5 + 0.5 * np.sin(start_phase) - 0.7) > 1e-6)
    ticks, powers, _ = _ticks_to_lock(ControllerConfig(law='sine', branch_jump=True), offset,
                                      start=start)
    assert ticks is not None
    assert final_phase_slope(offset, eta, powers[-1]) > 0


def test_noise_on_the_wanted_slope_never_triggers_a_branch_jump():
    config = ControllerConfig(law='sine', branch_jump=True)
    bank = SectionBank(config, 1)
    bank.set_targets([0.3], [1])
    rng = np.random.default_rng(3)
    eta = 2 * np.pi / PERIOD
    phases = []
    for _ in range(300):
        phase = 1.0 + eta * bank.power[0]
        phases.append(phase)
        pr = 0.5 + 0.5 * np.sin(phase) + 2e-3 * rng.standard_normal()
        bank.update([pr], [0.5], DT, [2e-3])
    # On the wanted slope throughout: no step of a jump's size after acquiring.
    assert np.max(np.abs(np.diff(np.unwrap(phases))[20:])) < 0.05
    assert bank.locked[0]


def test_new_targets_for_some_sections_leave_the_others_locked():
    bank = SectionBank(ControllerConfig(lock_samples=2, lock_average=3), 3)
    bank.set_targets([0.5, 0.5, 0.5], [1, 1, 1])
    for _ in range(6):
        bank.update([0.5, 0.5, 0.5], [0.5, 0.5, 0.5], 1e-3)
    assert bank.locked.all()
    bank.set_targets([0.5, 0.3, 0.5], [1, -1, 1], changed=[False, True, False])
    assert list(bank.locked) == [True, False, True]
    assert list(bank.slope) == [1, -1, 1]
    # The changed one counts afresh: its window holds no reading from before.
    bank.update([0.5, 0.3, 0.5], [0.5, 0.5, 0.5], 1e-3)
    assert list(bank.locked) == [True, False, True]


def _underestimated_plant(config, samples, amplitude_seen=0.15):
    """Run a sine plant of amplitude 1/2 whose amplitude reading says less (steps overshoot)."""
    bank = SectionBank(config, 1)
    bank.set_targets([0.55], [1])
    bank.power[:] = 0.0
    eta = 2 * np.pi / PERIOD
    errors = []
    for _ in range(samples):
        pr = 0.5 + 0.5 * np.sin(0.3 + eta * bank.power[0])
        errors.append(0.55 - pr)
        bank.update([pr], [amplitude_seen], DT)
    return np.array(errors), bank


def test_a_section_whose_steps_overshoot_damps_its_gain_and_locks():
    # The reading's slope is 3.5 times what the law assumes: 0.9 of the step
    # it computes is 3.2 of the one it needs, and the error flips and grows.
    undamped, bank = _underestimated_plant(ControllerConfig(law='sine', damping_floor=1.0), 300)
    assert not bank.locked[0]
    assert np.all(np.abs(undamped[-20:]) > 1e-3)
    damped, bank = _underestimated_plant(ControllerConfig(law='sine'), 300)
    assert bank.locked[0]
    assert np.all(np.abs(damped[-20:]) < 1e-3)
    assert bank.damping[0] < 1.0


def test_damping_leaves_a_loop_that_does_not_overshoot_as_fast_as_before():
    right, _ = _underestimated_plant(ControllerConfig(law='sine'), 60, amplitude_seen=0.5)
    undamped, _ = _underestimated_plant(ControllerConfig(law='sine', damping_floor=1.0), 60,
                                        amplitude_seen=0.5)
    np.testing.assert_array_equal(right, undamped)
    assert abs(right[-1]) < 1e-6


def test_damping_floor_out_of_range_is_refused():
    with pytest.raises(ValueError, match='damping_floor'):
        ControllerConfig(damping_floor=0.0)
