"""The live node's topic names, which `emotive-bag process` writes too: `<ns>/<node_name>/<output>`."""

from __future__ import annotations

from collections.abc import Iterable

from emotive_core.errors import EmotiveError
from emotive_stream.outputs import OUTPUT_NAMES

__all__ = ["NamespaceError", "check_namespace", "output_topics", "topic_namespace"]


class NamespaceError(EmotiveError):
    """A namespace that is not an absolute ROS namespace."""


def topic_namespace(topic: str) -> str:
    """The namespace of a topic name: `/event_camera/events` -> `/event_camera`, `/events` -> `/`."""
    return "/" + topic.strip("/").rpartition("/")[0]


def check_namespace(namespace: str) -> str:
    """`namespace` as ROS writes it (absolute, no trailing slash except `/`), else NamespaceError."""
    ns = namespace.rstrip("/") or namespace[:1]  # "/" stays, "" stays empty (refused)
    parts = ns.split("/")[1:] if ns != "/" else []
    ok = ns.startswith("/") and all(
        p and (p[0].isalpha() or p[0] == "_") and all(c.isalnum() or c == "_" for c in p) for p in parts
    )
    if not ok:
        raise NamespaceError(
            f"namespace {namespace!r}: expected an absolute ROS namespace like /event_camera or / "
            "(letters, digits and _, each part starting with a letter or _); emotive-bag process "
            "--namespace NS sets it"
        )
    return ns


def output_topics(
    node_name: str = "emotive_node", outputs: Iterable[str] = OUTPUT_NAMES, namespace: str = "/"
) -> dict[str, str]:
    """Output name -> topic, as the live node in `namespace` names them (`~/flow` of `emotive_node`
    in `/event_camera`: `/event_camera/emotive_node/flow`; in `/`: `/emotive_node/flow`)."""
    ns = check_namespace(namespace).rstrip("/")
    return {name: f"{ns}/{node_name.strip('/')}/{name}" for name in outputs}
