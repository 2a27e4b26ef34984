"""Topic and service names of the graph (DESIGN.md: /chip/..., /mesh/<section_id>/...).

Section controllers are nodes named ``<section_id>`` in namespace ``/mesh``,
so their private names ``~/state`` etc. resolve to the names below.
"""

from typing import Any

CHIP_NAMESPACE = '/chip'
MESH_NAMESPACE = '/mesh'
# Every detector's current, one message a sample, in the order of DETECTORS (latched).
PHOTOCURRENTS = '/chip/photocurrents'
DETECTORS = '/chip/detectors'
RECEIVERS = '/chip/receivers'
GROUND_TRUTH = '/chip/ground_truth'
SET_INPUT_VECTOR = '/chip/set_input_vector'
INJECT_DISTURBANCE = '/chip/inject_disturbance'
SET_LASER = '/chip/set_laser'
GET_HEATER_VOLTAGES = '/chip/get_heater_voltages'
CHIP_PARAMETERS = '/chip/set_parameters'
CLOCK = '/clock'
# rosgraph_msgs/Clock from a recorder: the time up to which it holds every lockstep topic.
RECORDED = '/chip/recorded'
DIAGNOSTICS = '/diagnostics'


def section_node(section_id: str) -> str:
    """Fully qualified name of a section's controller node."""
    return f'{MESH_NAMESPACE}/{section_id}'


def heater_command(section_id: str) -> str:
    """Topic a section's controller publishes its heater command on."""
    return f'{section_node(section_id)}/heater_command'


def section_state(section_id: str) -> str:
    """Topic of a section's SectionState."""
    return f'{section_node(section_id)}/state'


def section_config(section_id: str) -> str:
    """Latched topic of a section's SectionConfig."""
    return f'{section_node(section_id)}/config'


def set_target(section_id: str) -> str:
    """Service that sets a section's target PR and slope."""
    return f'{section_node(section_id)}/set_target'


def set_power(section_id: str) -> str:
    """Service that holds an open-loop section's heater at a given power."""
    return f'{section_node(section_id)}/set_power'


def lockstep_topics(structure: Any) -> list[str]:
    """Topics with a message per lockstep sample, as ``RECORDED`` reports on them.

    The photocurrents, the receivers (if the chip has any) and every
    section's heater command, for a photonic_mesh ChipStructure.
    """
    topics = [PHOTOCURRENTS] + ([RECEIVERS] if structure.receiver_ids else [])
    return topics + [heater_command(s) for s in structure.all_section_ids]
