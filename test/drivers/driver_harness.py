"""Helpers for the in-process driver tests (unique module name: import it directly)."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node

from nfs_ros.nodes.qos import STREAM_QOS


class Collector:
    """Subscribes a probe node to a topic and keeps every message."""

    def __init__(self, node: Node, msg_type: Any, topic: str, *, sensor_qos: bool = True) -> None:
        self.messages: list[Any] = []
        self._cond = threading.Condition()
        # The streams' own reliable deep QoS: a best-effort depth-5 reader on a busy test
        # executor loses the driver's bursts and the counts the tests wait for come late.
        qos = STREAM_QOS if sensor_qos else 10
        self._sub = node.create_subscription(msg_type, topic, self._cb, qos)

    def _cb(self, msg: Any) -> None:
        with self._cond:
            self.messages.append(msg)
            self._cond.notify_all()

    def wait_for(self, predicate: Callable[[list[Any]], bool], timeout: float = 30.0) -> bool:
        with self._cond:
            return self._cond.wait_for(lambda: predicate(self.messages), timeout)

    def count(self) -> int:
        with self._cond:
            return len(self.messages)


def diagnostic_levels(diags: Collector, name_part: str) -> list[tuple[int, str, dict[str, str]]]:
    """(level, message, values) of every status whose name contains ``name_part``."""
    out = []
    for arr in list(diags.messages):
        assert isinstance(arr, DiagnosticArray)
        for st in arr.status:
            if name_part in st.name:
                out.append(
                    (
                        st.level[0] if isinstance(st.level, bytes) else int(st.level),
                        st.message,
                        {kv.key: kv.value for kv in st.values},
                    )
                )
    return out


def wait_until(predicate: Callable[[], bool], timeout: float = 10.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.02)
    return predicate()
