"""What a configured section waits for before it reads the chip.

- ``after_observers``: ~/state has the subscribers that must see every
  state (the orchestrator and its recorder), so a lockstep chip, which starts
  once every section reads it, starts no earlier than they listen.
- ``after_chip_voltage``: the voltage the chip's driver holds on the heater,
  so a controller started again after a crash resumes from it, not from
  0 W (the sections downstream then keep their lock).

Each takes a ``then`` to run once, and returns the entities it made for the
node's teardown, as ``(destroy, entity)`` pairs.
"""

from __future__ import annotations

import time
from typing import Any, Callable, Optional

from photonic_interfaces.srv import GetHeaterVoltages
from photonic_ros import names
from rclpy.clock import Clock, ClockType

POLL_S = 0.2
# The chip's response writer drops a response once it has waited 2 s (the profile's
# max_blocking_time) for the client's reader to match: ask again after this long.
RESEND_S = 3.0


def _poll(node: Any, check: Callable[[float], bool]) -> list[tuple[Callable, Any]]:
    """Run ``check(waited_s)`` every POLL_S until it returns True."""
    started = time.monotonic()

    def tick() -> None:
        if check(time.monotonic() - started):
            timer.cancel()   # in its own callback: no other thread holds it
    timer = node.create_timer(POLL_S, tick, clock=Clock(clock_type=ClockType.STEADY_TIME))
    return [(node.destroy_timer, timer)]


def after_observers(node: Any, publisher: Any, wanted: int, timeout_s: float,
                    then: Callable[[], None]) -> list[tuple[Callable, Any]]:
    """Run ``then`` once ``publisher`` has ``wanted`` subscribers, or after ``timeout_s``.

    The count is the writer's side of the match, which can come well after a
    subscriber has seen this publisher; states sent before it are lost to that
    subscriber (the states are volatile: README, 16x16 runs).
    """
    def check(waited: float) -> bool:
        count = publisher.get_subscription_count()
        if count < wanted and waited < timeout_s:
            return False
        if count < wanted:
            node.get_logger().warning(
                f'reading the chip after {waited:.1f} s (startup_timeout_s) with {count} '
                f'of {wanted} subscribers of ~/state (wait_for_observers): they miss the '
                'first states')
        then()
        return True
    return _poll(node, check)


def after_chip_voltage(node: Any, heater_id: str, timeout_s: float,
                       then: Callable[[Optional[float]], None]
                       ) -> list[tuple[Callable, Any]]:
    """Ask the chip for ``heater_id``'s voltage; ``then(volts)``, or ``then(None)`` in time.

    Asked again every RESEND_S without an answer. None also when the chip has
    published no sample yet: its initial voltage is then no command to resume from.
    """
    client = node.create_client(GetHeaterVoltages, names.GET_HEATER_VOLTAGES)
    state: dict[str, Any] = {'future': None, 'sent_s': 0.0, 'done': False}

    def finish(volts: Optional[float], why: str = '') -> None:
        if not state['done']:
            state['done'] = True
            if why:
                node.get_logger().warning(f'not resuming from the chip: {why}')
            then(volts)

    def on_answer(future: Any) -> None:
        response = future.result()
        if response is None or not response.success:
            finish(None, getattr(response, 'message', 'no answer'))
        elif response.sample < 0:
            finish(None)   # a fresh chip: nothing commanded yet
        else:
            finish(float(response.voltages_v[0]))

    def check(waited: float) -> bool:
        if state['done']:
            return True
        if waited >= timeout_s:
            finish(None, f'{names.GET_HEATER_VOLTAGES} gave nothing within {timeout_s:g} s '
                   '(startup_timeout_s)')
            return True
        unanswered = state['future'] is not None and waited - state['sent_s'] >= RESEND_S
        if (state['future'] is None or unanswered) and client.service_is_ready():
            if unanswered:   # a read: asking again is harmless
                client.remove_pending_request(state['future'])
            state['future'] = client.call_async(GetHeaterVoltages.Request(heater_ids=[heater_id]))
            state['future'].add_done_callback(on_answer)
            state['sent_s'] = waited
        return False
    return [(node.destroy_client, client)] + _poll(node, check)
