"""SectionLoop without ROS: its detectors from the chip's reading, dark current, dt, restarts."""

import math

import pytest
from builtin_interfaces.msg import Time
from photonic_interfaces.msg import Photocurrents
from photonic_mesh.control import ControllerConfig
from photonic_mesh.scalar_loop import scalar_reading, ScalarSection
from photonic_mesh.structure import make_structure
from section_controller_node.loop import PowerSchedule, SectionLoop
from section_controller_node.wiring import local_wiring

SECTION = 'out_r1_delta'   # a screen section: a receiver's diodes and an output MZI's
DT = 1e-3
IDS = make_structure('mesh', 4, 'clements').detector_ids


class Logger:
    """Collects what the loop logs."""

    def __init__(self) -> None:
        self.lines: list[str] = []

    def warning(self, text: str, **_: object) -> None:
        """Keep a warning."""
        self.lines.append(text)

    error = warning


def make_loop(target: float = 0.3) -> tuple[SectionLoop, Logger]:
    """Return a loop of SECTION on a 4x4 mesh holding 0.01 W, and its logger."""
    section = ScalarSection(ControllerConfig())
    section.set_target(target, 1)
    section.power = 0.01
    logger = Logger()
    return SectionLoop(local_wiring('mesh', 4, 'clements', SECTION), section, logger), logger


def reading(sample: int, currents: dict[str, float], laser_on: bool = True) -> Photocurrents:
    """Return the chip's Photocurrents of one sample: 9 A on every detector not given."""
    msg = Photocurrents(sample=sample, laser_on=laser_on,
                        currents_a=[currents.get(d, 9.0) for d in IDS])
    msg.header.stamp = Time(sec=0, nanosec=int(sample * DT * 1e9))
    return msg


def lit(loop: SectionLoop, scale: float = 1.0) -> dict[str, float]:
    """Return distinct currents for the section's detectors."""
    return {d: scale * (1 + i) * 1e-7 for i, d in enumerate(loop.wiring.detector_ids)}


def test_the_wiring_takes_exactly_the_sections_detectors_from_the_chips_reading():
    loop, _ = make_loop()
    wiring = loop.wiring
    assert [IDS[i] for i in wiring.positions] == list(wiring.detector_ids)
    assert set(wiring.detector_ids) == {wiring.sensor_detector, *wiring.total_detectors,
                                        *wiring.amplitude_detectors}
    assert any(d.startswith('rx_r') for d in wiring.detector_ids)
    assert wiring.n_detectors == len(IDS)


def test_a_sample_is_measured_with_the_dark_current_removed():
    loop, _ = make_loop()
    dark = {d: 1e-9 * (1 + i) for i, d in enumerate(loop.wiring.detector_ids)}
    brighter = {d: 2 * v for d, v in dark.items()}
    for sample, currents in enumerate((dark, brighter)):   # the mean of the two dark samples
        msg = reading(sample, currents, laser_on=False)
        assert loop.accepts(msg)
        loop.step(msg, DT, True)
    assert loop.dark_count == 2 and math.isnan(loop.measured_pr)
    currents = lit(loop)
    power = loop.step(reading(2, currents), DT, True)
    mean_dark = [1.5 * dark[d] for d in loop.wiring.detector_ids]
    want = scalar_reading(loop.wiring.wiring, [currents[d] for d in loop.wiring.detector_ids],
                          mean_dark)
    assert (loop.measured_pr, loop.amplitude) == pytest.approx(want, rel=1e-12)
    reference = ScalarSection(ControllerConfig())
    reference.set_target(0.3, 1)
    reference.power = 0.01
    assert power == reference.update(*want, DT) == loop.power_w
    assert loop.loop_period_s == pytest.approx(DT)


def test_the_period_comes_from_the_stamps_and_the_nominal_one_only_at_first():
    loop, _ = make_loop()
    loop.step(reading(0, lit(loop)), 0.5, True)
    assert loop.loop_period_s == 0.5
    loop.step(reading(3, lit(loop)), 0.5, True)     # three periods of DT later
    assert loop.loop_period_s == pytest.approx(3 * DT)


def test_old_samples_are_ignored_and_a_restart_at_zero_measures_dark_again():
    loop, logger = make_loop()
    loop.step(reading(0, lit(loop), laser_on=False), DT, True)
    loop.step(reading(1, lit(loop)), DT, True)
    assert not loop.accepts(reading(1, lit(loop)))            # already answered
    assert loop.accepts(reading(0, lit(loop), laser_on=False))   # a new chip run
    assert any('restarted at 0' in line for line in logger.lines)
    assert loop.dark_count == 0


def test_a_reading_of_another_chip_or_with_nan_holds_the_power():
    loop, logger = make_loop()
    held = loop.power_w
    short = reading(0, lit(loop))
    short.currents_a = short.currents_a[:-1]
    assert loop.step(short, DT, True) == held
    assert any('malformed reading: 33 currents, the chip has 34 detectors' in line
               for line in logger.lines), logger.lines
    currents = lit(loop)
    currents[loop.wiring.sensor_detector] = float('nan')
    assert loop.step(reading(1, currents), DT, True) == held
    assert any('non-finite' in line for line in logger.lines)


def test_a_held_loop_steps_through_its_schedule_by_sample_then_holds_the_last_power():
    loop, _ = make_loop()
    loop.schedule = PowerSchedule(start=3, every=2, powers=(0.02, 0.03), then=0.04)
    powers = [loop.step(reading(k, lit(loop)), DT, False) for k in range(9)]
    assert powers == [0.01, 0.01, 0.01, 0.02, 0.02, 0.03, 0.03, 0.04, 0.04]
    assert loop.schedule is None   # done: later set_power calls start afresh


def test_a_schedule_follows_the_sample_numbers_not_the_messages_and_ends_on_activation():
    loop, _ = make_loop()
    loop.schedule = PowerSchedule(start=2, every=3, powers=(0.02, 0.03), then=0.04)
    # Samples 3 and 4 never arrive: sample 5 is the second point's.
    assert [loop.step(reading(k, lit(loop)), DT, False) for k in (0, 2, 5)] == [0.01, 0.02, 0.03]
    loop.step(reading(6, lit(loop)), DT, True)   # the loop closes: the schedule is dropped
    assert loop.schedule is None
    assert PowerSchedule(start=2, every=3, powers=(0.02, 0.03), then=0.04).end == 8
