"""The event message types the package reads: ROS 2 type name -> short kind. Plain data.

Kept apart from `typestore` so that the node can use the table without the bag library.
"""

from __future__ import annotations

__all__ = ["EVENT_KINDS"]

#: ROS 2 event message type ("pkg/msg/Name") -> kind ("packet", "legacy_packet", "dvs", "prophesee").
EVENT_KINDS: dict[str, str] = {
    "event_camera_msgs/msg/EventPacket": "packet",
    "event_array_msgs/msg/EventArray": "legacy_packet",
    "dvs_msgs/msg/EventArray": "dvs",
    "prophesee_event_msgs/msg/EventArray": "prophesee",
}
