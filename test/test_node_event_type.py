"""Event type detection (`event_type: ''`): nothing a plain subscriber gets is lost, other types switch.

The driver runs in its own rclpy Context (its own DDS participant, as a separate process would),
its publisher appears after the node and publishes 1 ms packets at once, without waiting for
subscribers. The reference subscriber is in the driver's participant, created with the
publisher: matched at once, it gets every packet. (One in another participant, created with the
node, would let the old detection, which read any endpoint's type from the graph, subscribe
before the publisher appeared.)
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from typing import Any

import pytest
from test_node import NAMESPACE, H, Source

from emotive_stream.predictors import MeanDisplacementPredictor

PACKET = "event_camera_msgs/msg/EventPacket"
DVS = "dvs_msgs/msg/EventArray"
N_PACKETS = 120  # 1 ms packets: 0.12 s of a driver that has just started (the bar stays on the sensor)


class Graph:
    """Three participants, as three processes: the node (detect mode); a listener subscribing to
    the node's flow; and a driver that publishes events. Nothing of the event type is in the graph
    before the driver's publisher appears."""

    def __init__(self, node_ctx: Any, listener_ctx: Any, driver_ctx: Any) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.parameter import Parameter
        from sensor_msgs.msg import Image

        from emotive_ros.node import EmotiveNode
        from emotive_ros.output_publishers import OUTPUT_QOS

        self.node = EmotiveNode(
            predictor=MeanDisplacementPredictor(),
            context=node_ctx,
            namespace=NAMESPACE,
            parameter_overrides=[Parameter("window_ms", value=10), Parameter("queue_size", value=100)],
        )
        self.listener = rclpy.create_node("listener", context=listener_ctx)
        self.flows: list[Any] = []
        self.listener.create_subscription(
            Image, f"{NAMESPACE}/emotive_node/flow", self.flows.append, OUTPUT_QOS
        )
        self.driver = rclpy.create_node("driver", context=driver_ctx)
        self.reference_seqs: list[int] = []
        self.executors = [SingleThreadedExecutor(context=c) for c in (node_ctx, listener_ctx, driver_ctx)]
        for ex, n in zip(self.executors, (self.node, self.listener, self.driver), strict=True):
            ex.add_node(n)

    def spin_once(self, timeout_s: float) -> None:
        for ex in self.executors:
            ex.spin_once(timeout_sec=timeout_s / 2)

    def spin_until(self, cond: Callable[[], bool], timeout: float = 10.0) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and not cond():
            self.spin_once(0.01)
        return cond()

    def driver_knows_the_node(self) -> bool:
        """The driver's participant has discovered the node and its readers of the event topic: a
        publisher it creates now matches them at once (a driver or bag player that has been up a
        while, as a plain subscriber of the node's age would be matched)."""
        topic = f"{NAMESPACE}/events"
        readers = self.node.get_subscriptions_info_by_topic(topic)
        known = self.driver.get_subscriptions_info_by_topic(topic)
        nodes = self.driver.get_node_names_and_namespaces()
        return (self.node.get_name(), NAMESPACE) in nodes and len(known) == len(readers)

    def driver_publisher(self, source: Source, reference: bool = False) -> Any:
        """The driver's event publisher (a driver does not wait for subscribers). `reference`: also a
        plain subscriber of the same type in the driver's participant, matched at once, so it gets
        every packet: what any subscriber present from the start would get."""
        from emotive_ros.node import EVENT_QOS

        topic = f"{NAMESPACE}/events"
        if reference:
            self.driver.create_subscription(
                source.msg_type, topic, lambda m: self.reference_seqs.append(m.seq), EVENT_QOS
            )
        return self.driver.create_publisher(source.msg_type, topic, EVENT_QOS)

    def publish(self, pub: Any, source: Source, ks: range) -> None:
        """Publish packets `ks`, one per ~1 ms, spinning the other participants in between."""
        for k in ks:
            pub.publish(source.message(k))
            self.spin_once(0.001)

    def packets_received(self) -> int:
        """Packets the node took from DDS: decoded, or failed to decode."""
        stats = self.node.pipeline.decoder.stats
        return stats.packets + stats.bad_packets + self.node.stream.counters.bad_packets

    def close(self) -> None:
        for ex in self.executors:
            ex.shutdown()
        self.node.destroy_node()
        self.listener.destroy_node()
        self.driver.destroy_node()


@pytest.fixture
def graph(ros_context: Any) -> Iterator[Callable[..., Graph]]:
    import rclpy
    from rclpy.context import Context

    others = [Context(), Context()]  # the listener's and the driver's participants
    for ctx in others:
        rclpy.init(context=ctx)
    made: list[Graph] = []

    def make(**kwargs: Any) -> Graph:
        g = Graph(ros_context, *others, **kwargs)
        made.append(g)
        return g

    try:
        yield make
    finally:
        for g in made:
            g.close()
        for ctx in others:
            rclpy.shutdown(context=ctx)


def test_detect_mode_gets_every_packet_a_plain_subscriber_gets(graph: Callable[..., Graph]) -> None:
    g = graph()
    assert g.spin_until(lambda: g.node._pubs["flow"].get_subscription_count() > 0)
    assert g.node._any_subscriber() and g.spin_until(lambda: g.node.stream.active)  # decoding from the start
    assert g.spin_until(g.driver_knows_the_node)
    assert g.node.diagnostics().message == "waiting for the event topic"
    src = Source("evt3")
    g.publish(g.driver_publisher(src, reference=True), src, range(N_PACKETS))
    g.spin_until(lambda: len(g.reference_seqs) == N_PACKETS, 5.0)  # best effort: may miss some
    ref = g.reference_seqs
    assert ref[0] == 1 and len(ref) > N_PACKETS // 2  # the reference got the first packets
    g.spin_until(lambda: g.packets_received() >= len(ref) and g.node.idle(), 10.0)  # in flight
    got = g.packets_received()
    print(f"reference: {len(ref)} packets (seq {ref[0]}..{ref[-1]}); node: {got}")
    assert g.node.event_type == PACKET
    assert got >= len(ref), f"node {got} packets, reference {len(ref)} (seq {ref[0]}..{ref[-1]})"
    assert g.node.pipeline.decoder.stats.seq_gaps == 0
    assert g.node.pipeline.windower.stats.events_in >= len(ref) * H  # every event of those packets
    status = g.node.diagnostics()
    values = {kv.key: kv.value for kv in status.values}
    assert values["event_type"] == PACKET and values["event_type_switches"] == "0"
    assert status.message == "running"


def test_detect_mode_switches_to_another_known_type_and_back(graph: Callable[..., Graph]) -> None:
    """evt3 packets flow; that driver goes and a dvs_msgs one comes: the node switches, and the dvs
    arrays meet a fresh decoder (not one fixed to evt3); then an EventPacket driver again."""
    g = graph()
    assert g.node.event_type == PACKET  # assumed at once, before any publisher
    assert g.spin_until(lambda: g.node._pubs["flow"].get_subscription_count() > 0)
    for n, kind, switches in ((1, "evt3", 0), (2, "dvs", 1), (3, "mono", 2)):
        src = Source(kind)
        pub = g.driver_publisher(src)
        want = DVS if kind == "dvs" else PACKET
        assert g.spin_until(lambda w=want: g.node.event_type == w, 5.0)
        assert g.spin_until(lambda p=pub: p.get_subscription_count() > 0, 5.0)  # the driver sees it
        g.publish(pub, src, range(31))  # windows ending at +20, +30 ms
        assert g.spin_until(lambda n=n: len(g.flows) >= n, 20.0), (kind, g.node.counters)
        g.driver.destroy_publisher(pub)
        values = {kv.key: kv.value for kv in g.node.diagnostics().values}
        assert values["event_type"] == want and values["event_type_switches"] == str(switches)
        assert values["bad_packets"] == "0", values["last_error"]
    assert g.node.intake.sub.topic_name == f"{NAMESPACE}/events"


def test_detect_mode_with_another_type_already_in_its_own_participant(ros_context: Any) -> None:
    """A same-process publisher of another type: the node subscribes to its type at once (Fast DDS
    refuses two types on one topic in one participant)."""
    import rclpy
    from dvs_msgs.msg import EventArray

    from emotive_ros.node import EVENT_QOS, EmotiveNode

    helper = rclpy.create_node("helper", context=ros_context)
    helper.create_publisher(EventArray, f"{NAMESPACE}/events", EVENT_QOS)
    node = EmotiveNode(predictor=MeanDisplacementPredictor(), context=ros_context, namespace=NAMESPACE)
    try:
        assert node.event_type == DVS
        assert node.intake.sub is not None
    finally:
        node.destroy_node()
        helper.destroy_node()
