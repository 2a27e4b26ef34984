"""
What a bag's topics are played with: their message classes and their QoS.

``playback_qos`` chooses each topic's QoS from the offers its publishers
made when it was recorded (``offered_qos_profiles``), as rosbag2's player
does; ``schema_mismatch`` tells when the bag's definition of a type differs
from the installed one.
"""

from __future__ import annotations

from typing import Any

import yaml

from photonic_ros.bag import BagError, schema_text
from photonic_ros.bag import message_class as import_message_class

from .bag_reader import BadBag, one_line, TopicInfo

# rclcpp's default publisher depth (rosbag2's player keeps it for every topic).
DEFAULT_PLAY_DEPTH = 10


def message_class(type_name: str, where: str = '') -> type:
    """Import the class of ``pkg/msg/Type``; ``BadBag`` (starting with ``where``) if missing."""
    try:
        return import_message_class(type_name)
    except BagError as error:
        where = f'{where}: ' if where else ''
        raise BadBag(f'{where}{error}: it cannot be published') from None


def _normalised_definition(text: str) -> list[str]:
    lines = []
    for line in text.splitlines():
        line = ' '.join(line.split('#', 1)[0].split())
        if line:
            lines.append(line)
    return lines


def schema_mismatch(type_name: str, bag_schema: str) -> bool:
    """Tell whether a bag's ``ros2msg`` text differs from the installed definition."""
    try:
        installed = schema_text(type_name)
    except BagError:
        return False  # no .msg files to compare with
    return _normalised_definition(installed) != _normalised_definition(bag_schema)


def _qos_entries(topic: TopicInfo) -> list[dict[str, Any]]:
    offered = topic.offered_qos
    if offered in (None, ''):
        return []
    if isinstance(offered, str):
        try:
            offered = yaml.safe_load(offered)
        except yaml.YAMLError as error:
            raise BadBag(f'topic {topic.name}: offered_qos_profiles is not YAML '
                         f'({one_line(error)})') from None
    if offered is None:
        return []
    if not isinstance(offered, list) or not all(isinstance(e, dict) for e in offered):
        raise BadBag(f'topic {topic.name}: offered_qos_profiles is not a list of profiles')
    return offered


def _policy(enum: Any, value: Any, topic: str, key: str) -> Any:
    try:
        if isinstance(value, bool):
            raise ValueError
        if isinstance(value, int):
            return enum(value)
        return enum[str(value).upper()]
    except (KeyError, ValueError):
        raise BadBag(f'topic {topic}: offered_qos_profiles has {key}: {value!r}, which is '
                     'not a QoS policy') from None


def _duration_ns(value: Any, topic: str, key: str) -> int:
    if value in (None, 0):
        return 0
    try:
        return int(value['sec']) * 1_000_000_000 + int(value['nsec'])
    except (KeyError, TypeError, ValueError):
        raise BadBag(f'topic {topic}: offered_qos_profiles has {key}: {value!r}, not '
                     'sec/nsec') from None


def playback_qos(topic: TopicInfo) -> Any:
    """
    Return the QoS to publish ``topic`` with, from its recorded offers.

    rosbag2's player rule (``Rosbag2QoS::adapt_offer_to_recorded_offers``):
    when every recorded offer has the same reliability, durability, deadline,
    liveliness and lease duration, that offer (lifespan included), else
    rclcpp's default (reliable, volatile). History is keep-last with the
    recorded depth when the offer was keep-last with a depth, else depth 10.
    """
    from rclpy.duration import Duration
    from rclpy.qos import (DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile,
                           ReliabilityPolicy)

    name = topic.name
    offers = []
    for entry in _qos_entries(topic):
        offers.append({
            'history': _policy(HistoryPolicy, entry.get('history', 'keep_last'), name,
                               'history'),
            'depth': int(entry.get('depth', 0) or 0),
            'reliability': _policy(ReliabilityPolicy, entry.get('reliability', 'reliable'),
                                   name, 'reliability'),
            'durability': _policy(DurabilityPolicy, entry.get('durability', 'volatile'), name,
                                  'durability'),
            'deadline': _duration_ns(entry.get('deadline'), name, 'deadline'),
            'lifespan': _duration_ns(entry.get('lifespan'), name, 'lifespan'),
            'liveliness': _policy(LivelinessPolicy, entry.get('liveliness', 'system_default'),
                                  name, 'liveliness'),
            'lease': _duration_ns(entry.get('liveliness_lease_duration'), name,
                                  'liveliness_lease_duration'),
        })
    compatible = ('reliability', 'durability', 'deadline', 'liveliness', 'lease')
    if not offers or any(any(offer[key] != offers[0][key] for key in compatible)
                         for offer in offers[1:]):
        return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=DEFAULT_PLAY_DEPTH,
                          reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.VOLATILE)
    offer = offers[0]
    depth = offer['depth'] if offer['history'] == HistoryPolicy.KEEP_LAST and offer['depth'] \
        else DEFAULT_PLAY_DEPTH
    known = (ReliabilityPolicy.RELIABLE, ReliabilityPolicy.BEST_EFFORT)
    reliability = offer['reliability'] if offer['reliability'] in known \
        else ReliabilityPolicy.RELIABLE
    durability = offer['durability'] if offer['durability'] in (
        DurabilityPolicy.TRANSIENT_LOCAL, DurabilityPolicy.VOLATILE) \
        else DurabilityPolicy.VOLATILE
    liveliness = offer['liveliness'] if offer['liveliness'] in (
        LivelinessPolicy.AUTOMATIC, LivelinessPolicy.MANUAL_BY_TOPIC) \
        else LivelinessPolicy.SYSTEM_DEFAULT
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=reliability,
                      durability=durability, deadline=Duration(nanoseconds=offer['deadline']),
                      lifespan=Duration(nanoseconds=offer['lifespan']), liveliness=liveliness,
                      liveliness_lease_duration=Duration(nanoseconds=offer['lease']))
