"""Supervision (issue 18): a controller process killed mid-run is restarted and costs no lock.

``photonic up`` restarts the process after a back-off, the lockstep chip holds
its sections (their heaters keep the last command) and steps on, and the new
process resumes from the voltages the chip holds. The other sections must
stay locked throughout (from 0 W, a downstream section's error reached 0.49),
and the restarted ones lock again: one of three processes of a 4x4, and two
of four (32 of 63 sections) of an 8x8 at once.
"""

import os
import re
import signal
import time

import pytest
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.node import Node

from graph_harness import CONFIG_DIR, start_up, stop
from photonic_cli.graph_config import load_config
from photonic_interfaces.msg import SectionState
from photonic_ros import names, qos
from photonic_ros.runner import make_executor

pytestmark = pytest.mark.ros


class States(Node):
    """Every state of every section, with the wall time it arrived."""

    def __init__(self, context, section_ids):
        super().__init__('supervision_probe', context=context)
        self.states = {s: [] for s in section_ids}
        for section_id in section_ids:
            self.create_subscription(
                SectionState, names.section_state(section_id),
                lambda msg: self.states[msg.section_id].append((time.monotonic(), msg)),
                qos.LOCKSTEP, event_callbacks=SubscriptionEventCallbacks(
                    use_default_callbacks=False))

    def all_locked(self, after_s=0.0, restarted=()):
        """Every section's newest state, received after ``after_s``, says locked.

        A ``restarted`` section's must come from its new process: it has answered
        fewer samples than the chip published since the old process's last state
        before ``after_s`` (the old one answered every sample from 0; a state of
        the old one can still be taken after ``after_s``, and the probe may hear
        the new one only after it has answered many).
        """
        for section, log in self.states.items():
            if not (log and log[-1][0] > after_s and log[-1][1].locked):
                return False
            newest = log[-1][1]
            old = max((m.sample for t, m in log if t <= after_s), default=0)
            if section in restarted and newest.samples_answered > newest.sample - old:
                return False
        return True


@pytest.mark.parametrize('n_modes, per_process, victims', [
    (4, 5, ('controllers_1',)),                   # 3 processes, the middle one
    (8, 16, ('controllers_1', 'controllers_3')),  # 63 sections in 4 processes, two at once
])
def test_a_killed_controller_process_is_restarted_and_the_mesh_stays_locked(
        ros_context, spin_until, tmp_path, fastdds_shm_cleanup, n_modes, per_process, victims):
    config = tmp_path / f'mesh{n_modes}.yaml'
    config.write_text((CONFIG_DIR / 'mesh4.yaml').read_text().replace(
        'n_modes: 4', f'n_modes: {n_modes}').replace(
        'mode: hosted', f'mode: hosted\n  per_process: {per_process}'))
    groups = load_config(config).hosted_groups()
    killed = {s for name in victims for s in groups[int(name.rsplit('_', 1)[1])]}
    log = tmp_path / 'up.log'
    process = start_up(config, log)
    probe = States(ros_context, [s for group in groups for s in group])
    executor = make_executor('events', ros_context)
    executor.add_node(probe)
    try:
        assert spin_until(executor, probe.all_locked, 180.0), log.read_text()[-3000:]
        pids = [int(re.search(rf'started {name} \(pid (\d+)\)', log.read_text()).group(1))
                for name in victims]
        killed_at = time.monotonic()
        for pid in pids:
            os.kill(pid, signal.SIGKILL)
        assert spin_until(executor, lambda: all(f'restarted {name}' in log.read_text()
                                                for name in victims), 60.0), \
            log.read_text()[-3000:]
        assert spin_until(executor, lambda: probe.all_locked(killed_at, killed), 120.0), \
            log.read_text()[-3000:]
        relocked_at = time.monotonic()
        assert process.poll() is None, 'photonic up stopped'
    finally:
        executor.shutdown()
        probe.destroy_node()
        code = stop(process)
    text = log.read_text()
    assert code == 0, text[-3000:]
    for name in victims:
        assert re.search(rf'{name} \(exit -9\) died; restarting it in 1 s \(restart 1 of 3\)',
                         text), text[-3000:]
    # After the kill the chip waited for the lost sections for at most hold_after_silence_s
    # (3 s: 3 timeouts), then held them (or they were back first); one more under load at
    # the most. Timeouts before the kill (a loaded machine stalls a sample) do not count.
    before, after = text.split(f'{victims[0]} (exit -9) died', 1)
    counts = [[int(n) for n in re.findall(r'\((\d+) lockstep timeouts so far\)', part)]
              for part in (before, after)]
    since_kill = max(counts[1], default=0) - max(counts[0], default=0)
    assert 0 < since_kill <= 4, counts
    for section in set(probe.states) - killed:
        during = [m for t, m in probe.states[section] if killed_at <= t <= relocked_at]
        assert during and all(m.locked for m in during), (
            section, [(m.sample, m.error) for m in during if not m.locked][:5])
    for section in killed:   # each resumed from what the chip held on its heater
        assert re.search(rf'\[mesh\.{section}\]: resuming from [0-9.e-]+ W', text), section
