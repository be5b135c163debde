"""The node's event subscription: subscribe by type name, and in detect mode follow the publishers' type.

Detect mode (`event_type` ''; settings.EVENT_TYPE_RULE): subscribe at once to the publishers'
type, else `settings.DEFAULT_EVENT_TYPE`, and poll the graph every `DETECT_PERIOD_S`.
Subscribed to a type that no publisher has while a publisher has another known type: switch to
that type (logged, counted in `switches`); packets of the new type published before the new
subscription matches are lost. DDS cannot hold subscriptions of two types on one topic in one
participant, so the old subscription goes first.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable

from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.qos import QoSProfile

from emotive_ros.event_intake import EventIntake
from emotive_stream import settings

__all__ = ["DETECT_PERIOD_S", "EventTypeWatch"]

#: Graph poll period while detecting the event type (s).
DETECT_PERIOD_S = 0.02


class EventTypeWatch:
    """The event subscription of `node` on `topic` (relative name), taken by `intake`'s thread.

    `event_type` is '' (detect) or a `pkg/msg/Name`; `restart(then)` is called on a switch, after
    the old subscription is gone, to drop the old type's packets and restart the stream.
    `warn_once(key, text)` logs a warning once per key.
    """

    def __init__(
        self,
        node: Node,
        topic: str,
        event_type: str,
        qos: QoSProfile,
        intake: EventIntake,
        on_switch: Callable[[], None],
        warn_once: Callable[[str, str], None],
    ) -> None:
        self.node, self.topic, self.qos, self.intake = node, topic, qos, intake
        self._on_switch, self._warn_once = on_switch, warn_once
        self._import_failed: set[str] = set()
        self.event_type = ""  # the subscribed type; '' while none
        self.switches = 0  # detect mode: subscriptions switched to a publisher's type
        self.detecting = not event_type
        if event_type:
            self.subscribe(event_type)
        else:
            self.poll()
            if self.intake.sub is None:
                self._try_subscribe(settings.DEFAULT_EVENT_TYPE)
            node.create_timer(DETECT_PERIOD_S, self.poll)

    @property
    def waiting(self) -> bool:
        """True while there is no subscription, or (detect mode) no publisher of its type."""
        sub = self.intake.sub
        return sub is None or (self.detecting and not sub.get_publisher_count())

    def poll(self) -> None:
        """Detect mode: switch the subscription to the publishers' type when it differs."""
        topic = self.node.resolve_topic_name(self.topic)
        types = sorted({info.topic_type for info in self.node.get_publishers_info_by_topic(topic)})
        if not types or self.event_type in types:
            return
        usable = [t for t in types if t in settings.EVENT_TYPES]
        if not usable:
            self._warn_once(
                f"type:{types}",
                f"{topic} carries {types}, none of them an event type ({', '.join(settings.EVENT_TYPES)})",
            )
            return
        if self.intake.sub is not None:
            self.node.get_logger().info(
                f"{topic}: the publisher's type is {usable[0]}, not {self.event_type}: switching"
            )
            with self.intake.sub_lock:
                self.node.destroy_subscription(self.intake.sub)
                self.intake.sub = None
            self.switches += 1
            # the executor thread: no packet arrives meanwhile; the new type's packets must not meet
            # a decoder fixed to the old encoding
            self.intake.drop_waiting(self._on_switch)
        self._try_subscribe(usable[0])

    def _try_subscribe(self, type_name: str) -> None:
        """`subscribe`, a refusal by the middleware logged once (the next poll tries again), e.g.
        another type's publisher on the topic in this very process."""
        try:
            self.subscribe(type_name)
        except _rclpy.RCLError as err:  # what rclpy raises for an rcl / rmw failure
            self._warn_once(f"sub:{type_name}", f"cannot subscribe to the event topic as {type_name}: {err}")

    def subscribe(self, type_name: str) -> None:
        """Subscribe to the event topic as `type_name`; `event_type` is '' if that fails."""
        pkg, _, cls = type_name.split("/")
        self.event_type = ""
        try:
            msg_cls = getattr(importlib.import_module(f"{pkg}.msg"), cls)
        except (ImportError, AttributeError) as err:  # said once: detect mode asks again every poll
            if type_name not in self._import_failed:
                self._import_failed.add(type_name)
                self.node.get_logger().error(f"cannot import {type_name} for rclpy ({err}); was it built?")
            return
        with self.intake.sub_lock:
            self.intake.sub = self.node.create_subscription(
                msg_cls, self.topic, self.intake.put, self.qos, callback_group=self.intake.group
            )
        self.event_type = type_name
        self.node.get_logger().info(f"subscribed to {self.intake.sub.topic_name} ({type_name}, best effort)")
