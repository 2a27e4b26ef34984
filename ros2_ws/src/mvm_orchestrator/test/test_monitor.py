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


def feed(monitor, samples, pr, active=True, locked=False, target=0.5):
    for sample in samples:
        monitor._on_state(SECTION, SectionState(section_id=SECTION, sample=sample,
                                                measured_pr=pr, active=active, locked=locked,
                                                target_pr=target, slope=1))


def test_pr_mean_averages_the_last_window_of_active_states(monitor):
    assert math.isnan(monitor.pr_mean(SECTION))
    feed(monitor, range(0, 10), 0.2)
    feed(monitor, range(10, 15), 0.9, active=False)  # holding: not the loop's PR
    assert math.isnan(monitor.pr_mean(SECTION))
    feed(monitor, range(15, 20), 0.4)
    assert monitor.pr_mean(SECTION) == pytest.approx(0.4)  # only states after the hold
    feed(monitor, range(20, 300, 10), 0.45)                # decimated: the last 10 states
    assert monitor.pr_mean(SECTION) == pytest.approx(0.45)


def test_pr_mean_never_mixes_states_of_another_lock_or_target(monitor):
    # A lagging monitor lost states between; the lock flag says where the lock began.
    feed(monitor, range(0, 10), 0.2)
    feed(monitor, range(100, 103), 0.5, locked=True)
    assert monitor.pr_mean(SECTION) == pytest.approx(0.5)
    feed(monitor, range(103, 105), 0.7, locked=True, target=0.7)
    assert monitor.pr_mean(SECTION) == pytest.approx(0.7)
