"""The single-section loop in floats agrees with SectionBank of one section, sample by sample."""

import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from photonic_mesh.control import ControllerConfig, SectionBank
from photonic_mesh.measurement import Measurement
from photonic_mesh.scalar_loop import ScalarSection, scalar_reading
from photonic_mesh.structure import make_structure, SectionWiring

PERIOD = 50e-3
# Relative agreement: np.arcsin, expm1 and mean may differ from math's by an ulp.
RTOL = 1e-9

configs = st.builds(
    ControllerConfig,
    law=st.sampled_from(['sine', 'integral']),
    lock_average=st.sampled_from([1, 4]),
    lock_samples=st.sampled_from([3, 10]),
    heater_time_constant_s=st.sampled_from([0.0, 3e-4, 1e-3]),
    command_latency_samples=st.sampled_from([0, 1, 2]),
    damping_floor=st.sampled_from([0.05, 1.0]))


@settings(max_examples=60, deadline=None)
@given(config=configs, target=st.floats(0.02, 0.98), slope=st.sampled_from([1, -1]),
       amplitude=st.floats(0.2, 0.5), offset=st.floats(0, 2 * math.pi),
       start=st.floats(0.0, 0.2), noise=st.sampled_from([0.0, 2e-3]),
       seed=st.integers(0, 2 ** 16))
def test_scalar_section_follows_the_bank(config, target, slope, amplitude, offset, start,
                                         noise, seed):
    # Targets beyond the amplitude exercise the unreachable sweep and climb;
    # mid-run a new target, an open loop and a power set from outside.
    rng = np.random.default_rng(seed)
    bank, single = SectionBank(config, 1), ScalarSection(config)
    bank.set_targets([target], [slope])
    single.set_target(target, slope)
    bank.power[:] = start
    single.power = start
    eta = 2 * math.pi / PERIOD
    dt = 1e-3
    for k in range(300):
        if k == 150:
            bank.set_targets([1 - target], [-slope])
            single.set_target(1 - target, -slope)
        if k == 200:
            bank.active[:] = single.active = False
        if k == 220:
            bank.power[:] = single.power = 0.07
        if k == 230:
            bank.active[:] = single.active = True
        pr = 0.5 + amplitude * math.sin(offset + eta * float(bank.power[0]))
        pr += noise * rng.standard_normal()
        want = float(bank.update([pr], [amplitude], dt)[0])
        got = single.update(pr, amplitude, dt)
        assert got == pytest.approx(want, rel=RTOL, abs=1e-15), f'sample {k}'
        assert (single.locked, single.saturated, single.settled) == (
            bool(bank.locked[0]), bool(bank.saturated[0]), bool(bank.settled[0])), f'sample {k}'


def test_a_target_out_of_reach_saturates_the_scalar_section_too():
    # PR = 0.5 + 0.3 sin(...) never reaches 0.83: the loop sweeps, then holds the top.
    single = ScalarSection(ControllerConfig())
    single.set_target(0.83, 1)
    eta = 2 * math.pi / PERIOD
    for _ in range(2000):
        single.update(0.5 + 0.3 * math.sin(eta * single.power), 0.3, 1e-3)
    assert single.saturated and single.settled and not single.locked
    assert math.sin(eta * single.power) == pytest.approx(1.0, abs=1e-3)


def test_bad_targets_and_bank_only_options_are_refused():
    single = ScalarSection(ControllerConfig())
    with pytest.raises(ValueError, match=r'\[0, 1\]'):
        single.set_target(1.5, 1)
    with pytest.raises(ValueError, match='slope'):
        single.set_target(0.5, 0)
    with pytest.raises(ValueError, match='branch_jump'):
        ScalarSection(ControllerConfig(branch_jump=True))


@pytest.mark.parametrize('wiring', make_structure('mesh', 4, 'clements').sections
                         + make_structure('paper', 2, 'clements').sections,
                         ids=lambda w: w.section_id)
def test_scalar_reading_is_measurements_for_every_kind_of_section(wiring: SectionWiring, rng):
    n_detectors = 1 + max(wiring.sensor, *wiring.total, *wiring.amplitude_detectors)
    for _ in range(20):
        currents = rng.uniform(0.0, 1e-6, n_detectors)
        dark = rng.uniform(0.0, 2e-8, n_detectors)
        pr, amplitude = Measurement((wiring,))(currents, dark)
        got = scalar_reading(wiring, currents.tolist(), dark.tolist())
        assert got == pytest.approx((pr[0], amplitude[0]), rel=1e-12, abs=1e-15)
    # Dark: no light on the total detectors gives PR 1/2, as Measurement does.
    dark = [1e-9] * n_detectors
    assert scalar_reading(wiring, dark, dark)[0] == 0.5
