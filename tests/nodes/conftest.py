"""Fixtures for tests that run the real node graph: parameter files and a listener node."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
import waiting
import yaml


class Listener:
    """An rclpy node in the test process that records messages of some topics."""

    def __init__(self) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        if not rclpy.ok():
            rclpy.init()
        self.node = rclpy.create_node(f'test_listener_{time.monotonic_ns()}')
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)
        self.lock = threading.Lock()
        self.messages: dict[str, list[Any]] = {}
        self.subscriptions: dict[str, Any] = {}
        self._stop = threading.Event()
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _spin(self) -> None:
        while not self._stop.is_set():
            self.executor.spin_once(timeout_sec=0.05)

    def subscribe(self, topic: str, msg_type: Any, qos: Any) -> None:
        self.messages.setdefault(topic, [])

        def cb(msg: Any, topic: str = topic) -> None:
            with self.lock:
                self.messages[topic].append(msg)

        self.subscriptions[topic] = self.node.create_subscription(msg_type, topic, cb, qos)

    def unsubscribe(self, topic: str) -> None:
        """Leave `topic` (the reader unmatches at once: a reader that went away)."""
        self._stop.set()  # not while the executor waits on it
        self.thread.join(timeout=2)
        self.node.destroy_subscription(self.subscriptions.pop(topic))
        self._stop.clear()
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def get(self, topic: str) -> list[Any]:
        with self.lock:
            return list(self.messages.get(topic, []))

    def wait_for(self, cond: Callable[[], bool], timeout: float, what: str) -> None:
        waiting.wait_for(cond, timeout, what, poll=0.02)

    def close(self) -> None:
        self._stop.set()
        self.thread.join(timeout=2)
        self.executor.shutdown()
        self.node.destroy_node()


@pytest.fixture
def listener() -> Iterator[Listener]:
    lst = Listener()
    try:
        yield lst
    finally:
        lst.close()


@pytest.fixture
def params_file(tmp_path: Path) -> Callable[..., Path]:
    """Write a ROS parameter file {node: {param: value}} under /fsm."""

    def make(per_node: dict[str, dict[str, Any]], name: str = 'params.yaml') -> Path:
        doc = {f'/fsm/{node}': {'ros__parameters': params} for node, params in per_node.items()}
        path = tmp_path / name
        path.write_text(yaml.safe_dump(doc))
        return path

    return make
