"""The orchestrator's ``MeshMonitor`` fed section states directly (no graph)."""

import math

from photonic_interfaces.msg import SectionState
from photonic_mesh.structure import make_structure
import pytest

from mvm_orchestrator.monitor import MeshMonitor

SECTION = 'mzi_c0_r0_theta'


@pytest.fixture
def monitor(ros_context):
    node = MeshMonitor(make_structure('paper'), pr_window=10, context=ros_context)
    yield node
    node.destroy_node()


def feed(monitor, samples, pr, active=True):
    for sample in samples:
        monitor._on_state(SECTION, SectionState(section_id=SECTION, sample=sample,
                                                measured_pr=pr, active=active))


def test_pr_mean_averages_the_last_window_of_active_states(monitor):
    assert math.isnan(monitor.pr_mean(SECTION))
    feed(monitor, range(0, 10), 0.2)
    feed(monitor, range(10, 15), 0.9, active=False)  # holding: not the loop's PR
    assert monitor.pr_mean(SECTION) == pytest.approx(0.2)
    feed(monitor, range(15, 20), 0.4)
    assert monitor.pr_mean(SECTION) == pytest.approx(0.4)  # samples 10..19 only


def test_pr_mean_skips_states_from_before_a_gap_in_the_stream(monitor):
    # A lagging monitor lost samples 10..99; the states before them are from before the lock.
    feed(monitor, range(0, 10), 0.2)
    feed(monitor, range(100, 103), 0.5)
    assert monitor.pr_mean(SECTION) == pytest.approx(0.5)
