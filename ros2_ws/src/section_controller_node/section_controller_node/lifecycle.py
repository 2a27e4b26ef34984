"""A fix for rclpy's lifecycle nodes on the Jazzy wheels (DESIGN.md, wheel quirks)."""

from __future__ import annotations

from typing import Any, Callable

from lifecycle_msgs.srv import ChangeState
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy


def guard_change_state_service(node: Any) -> None:
    """Answer ``~/change_state`` with an unknown transition id by failing, not raising.

    On the Jazzy wheels the lifecycle state machine raises ``RCLError``
    inside the executor for a transition id that is not valid from the
    current state; by label it just fails. ``node`` is a LifecycleNode with
    a ``lifecycle_state`` label (the SectionController).
    """
    service = getattr(node, '_service_change_state', None)
    if service is None:
        return
    handle: Callable[[Any, Any], Any] = service.callback

    def guarded(request: ChangeState.Request, response: ChangeState.Response) -> Any:
        try:
            return handle(request, response)
        except _rclpy.RCLError as error:
            node.get_logger().error(
                f'lifecycle transition id={request.transition.id} '
                f'label={request.transition.label!r} rejected in state '
                f'{node.lifecycle_state}: {error}')
            response.success = False
            return response

    service.callback = guarded
