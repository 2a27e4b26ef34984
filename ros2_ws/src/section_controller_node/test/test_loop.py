"""SectionLoop without ROS: sample assembly, dark current, dt, restarts, bad readings."""

import math

import pytest
from builtin_interfaces.msg import Time
from photonic_interfaces.msg import Photocurrents
from photonic_mesh.control import ControllerConfig
from photonic_mesh.scalar_loop import scalar_reading, ScalarSection
from section_controller_node.loop import SectionLoop
from section_controller_node.wiring import local_wiring

SECTION = 'out_r1_delta'   # reads two groups: the receivers and an output MZI's
DT = 1e-3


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


def readings(loop: SectionLoop, sample: int, currents: dict[str, float], laser_on: bool = True):
    """Return each group's Photocurrents of one sample (ids reversed: order must not matter)."""
    stamp = Time(sec=0, nanosec=int(sample * DT * 1e9))
    out = {}
    for group, pairs in loop.wiring.groups.items():
        ids = [detector for _, detector in pairs][::-1] + ['someone_else']
        out[group] = Photocurrents(sample=sample, laser_on=laser_on, detector_ids=ids,
                                   currents_a=[currents.get(i, 0.0) for i in ids[:-1]] + [9.0])
        out[group].header.stamp = stamp
    return out


def feed(loop: SectionLoop, sample: int, currents: dict[str, float], laser_on: bool = True):
    """Add every group of a sample; return the complete readings (None until the last group)."""
    complete = None
    groups = readings(loop, sample, currents, laser_on)
    for index, (group, msg) in enumerate(groups.items()):
        complete = loop.add(group, msg)
        assert (complete is None) == (index < len(groups) - 1)
    return complete


def lit(loop: SectionLoop, scale: float = 1.0) -> dict[str, float]:
    """Return distinct currents for the section's detectors."""
    return {d: scale * (1 + i) * 1e-7 for i, d in enumerate(loop.wiring.detector_ids)}


def test_a_sample_is_measured_once_all_its_groups_arrived_with_the_dark_current_removed():
    loop, _ = make_loop()
    dark = {d: 1e-9 * (1 + i) for i, d in enumerate(loop.wiring.detector_ids)}
    brighter = {d: 2 * v for d, v in dark.items()}
    for sample, currents in enumerate((dark, brighter)):   # the mean of the two dark samples
        loop.step(sample, feed(loop, sample, currents, laser_on=False), DT, True)
    assert loop.dark_count == 2 and math.isnan(loop.measured_pr)
    currents = lit(loop)
    power = loop.step(2, feed(loop, 2, currents), DT, True)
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
    loop.step(0, feed(loop, 0, lit(loop)), 0.5, True)
    assert loop.loop_period_s == 0.5
    loop.step(3, feed(loop, 3, lit(loop)), 0.5, True)     # three periods of DT later
    assert loop.loop_period_s == pytest.approx(3 * DT)


def test_old_samples_are_ignored_and_a_restart_at_zero_measures_dark_again():
    loop, logger = make_loop()
    loop.step(0, feed(loop, 0, lit(loop), laser_on=False), DT, True)
    loop.step(1, feed(loop, 1, lit(loop)), DT, True)
    group, msg = next(iter(readings(loop, 1, lit(loop)).items()))
    assert loop.add(group, msg) is None                   # sample 1 again: already answered
    assert feed(loop, 0, lit(loop), laser_on=False)       # a new chip run
    assert any('restarted at 0' in line for line in logger.lines)
    assert loop.dark_count == 0


def test_a_reading_without_the_sections_detectors_or_with_nan_holds_the_power():
    loop, logger = make_loop()
    held = loop.power_w
    groups = readings(loop, 0, lit(loop))
    group = next(iter(groups))
    groups[group].detector_ids = ['someone_else']
    groups[group].currents_a = [1.0]
    complete = None
    for name, msg in groups.items():
        complete = loop.add(name, msg)
    assert loop.step(0, complete, DT, True) == held
    assert any('malformed reading' in line for line in logger.lines)
    currents = lit(loop)
    currents[loop.wiring.sensor_detector] = float('nan')
    assert loop.step(1, feed(loop, 1, currents), DT, True) == held
    assert any('non-finite' in line for line in logger.lines)


def test_incomplete_samples_beyond_the_pending_limit_are_dropped_with_a_warning():
    loop, logger = make_loop()
    group, _ = next(iter(loop.wiring.groups.items()))
    for sample in range(70):
        assert loop.add(group, readings(loop, sample, lit(loop))[group]) is None
    assert any('dropped incomplete sample 0' in line for line in logger.lines)
