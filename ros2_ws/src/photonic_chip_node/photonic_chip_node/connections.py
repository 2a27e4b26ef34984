"""Whether the graph connects the chip to every section it waits for, before sample 0.

A section is connected when its heater command publisher has matched the
chip's subscription and its process reads ``/chip/photocurrents`` once for
each of its sections. The graph is asked through the node's
``get_publishers_info_by_topic`` and ``get_subscriptions_info_by_topic``
only when a match count changes.
"""

from __future__ import annotations

from collections import Counter
from typing import Any, Iterable, Mapping

from photonic_ros import names

# A DDS participant (process): the GUID prefix of an endpoint's GID.
Participant = tuple[int, ...]


def participant(endpoint: Any) -> Participant:
    """Return the DDS participant of a graph endpoint (one per process): its GID's prefix."""
    return tuple(endpoint.endpoint_gid[:12])


class Connections:
    """What the graph still lacks for the chip's expected sections.

    ``graph`` is the chip node; ``command_subscriptions`` maps each section
    to the chip's subscription of its heater commands; ``readings`` is the
    chip's publisher of the photocurrents every section reads.
    """

    def __init__(self, graph: Any, command_subscriptions: Mapping[str, Any],
                 readings: Any) -> None:
        self._graph = graph
        self._command_subscriptions = command_subscriptions
        self._readings = readings
        self._read_at: tuple[Any, ...] | None = None  # what _read_by last said yes to
        self._commanders_at: dict[str, tuple[int, set[Participant]]] = {}

    def unconnected(self, expected: Iterable[str]) -> tuple[tuple[str, ...], tuple[str, ...]]:
        """Return expected sections lacking a command publisher, topics lacking readers."""
        expected = tuple(expected)
        sections = tuple(s for s in expected
                         if self._command_subscriptions[s].get_publisher_count() < 1)
        readers: Counter[Participant] = Counter()  # the photocurrents' readers per process
        known = True  # every connected section's commanding process is known
        for section in expected:
            if section in sections:
                continue
            commanders = self._commanders(section)
            known = known and commanders is not None
            readers.update(commanders or ())
        short = bool(expected) and (not known or not self._read_by(readers))
        return sections, (names.PHOTOCURRENTS,) if short else ()

    def _commanders(self, section: str) -> set[Participant] | None:
        """Return the processes (participants) that publish the section's heater commands.

        None while the graph shows fewer publishers than the subscription has
        matched. The graph is asked again when the number matched changes.
        """
        count = self._command_subscriptions[section].get_publisher_count()
        cached = self._commanders_at.get(section)
        if cached is None or cached[0] != count:
            seen = self._graph.get_publishers_info_by_topic(names.heater_command(section))
            if len(seen) < count:
                return None
            cached = self._commanders_at[section] = (count, {participant(e) for e in seen})
        return cached[1]

    def _read_by(self, readers: Counter[Participant]) -> bool:
        """Whether each process in ``readers`` reads the photocurrents that many times.

        Its sections' processes are those that publish their commands; the
        writer must also have matched every subscriber the graph shows. The
        writer's match count alone would count other subscribers (a recorder,
        the orchestrator) in place of a section's. Processes, not node names:
        the graph lost every node name of a process that had destroyed and
        made again nodes of the same names (the chip's bit-for-bit test).
        The graph is asked again only when the match count or ``readers`` change.
        """
        if not readers:
            return False
        count = self._readings.get_subscription_count()
        key = (count, frozenset(readers.items()))
        if self._read_at == key:
            return True
        seen = self._graph.get_subscriptions_info_by_topic(self._readings.topic_name)
        have = Counter(participant(e) for e in seen)
        if count >= len(seen) and all(have[p] >= n for p, n in readers.items()):
            self._read_at = key
            return True
        return False

    def stray_writers(self) -> tuple[str, ...]:
        """Return ``section: node`` for each other node that publishes a section's commands.

        Asked only of topics with more than one publisher. The chip cannot refuse
        a stray's messages (the wheels' rclpy gives no publisher GID per message);
        it names them in /diagnostics.
        """
        strays = []
        for section, subscription in self._command_subscriptions.items():
            if subscription.get_publisher_count() < 2:
                continue
            own = names.section_node(section)
            for info in self._graph.get_publishers_info_by_topic(names.heater_command(section)):
                node = f'{info.node_namespace.rstrip("/")}/{info.node_name}'
                if node != own:
                    strays.append(f'{section}: {node}')
        return tuple(strays)
