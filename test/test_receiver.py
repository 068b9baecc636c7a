"""The receive thread of recorder_node and foxglove_node (nodes.common.Receiver) without DDS:
how it ends."""

from __future__ import annotations

import threading

import pytest

from pfh_ros.nodes import common
from pfh_ros.nodes.common import Receiver, SubscriptionClosed

pytestmark = pytest.mark.ros  # imports rclpy


class Logger:
    def __init__(self) -> None:
        self.errors: list[str] = []

    def error(self, text: str) -> None:
        self.errors.append(text)


def test_a_failing_take_is_logged_once_and_asks_for_the_shutdown(monkeypatch):
    asked: list[str] = []
    done = threading.Event()
    monkeypatch.setattr(common.stopping, "request", lambda why: (asked.append(why), done.set()))
    calls = []

    def take_all() -> int:
        calls.append(1)
        if len(calls) == 3:
            raise ValueError("bad bytes")
        return 1

    logger = Logger()
    receiver = Receiver("test-rx", take_all, 0.001, 0.01, logger)
    receiver.start()
    assert done.wait(30.0), "the shutdown was not asked for"
    receiver.stop()
    assert len(calls) == 3
    assert len(logger.errors) == 1 and "ValueError('bad bytes')" in logger.errors[0]
    assert asked == ["test-rx failed"]


def test_a_closed_subscription_ends_the_thread_quietly(monkeypatch):
    asked: list[str] = []
    monkeypatch.setattr(common.stopping, "request", asked.append)

    closed = threading.Event()

    def take_all() -> int:
        closed.set()
        raise SubscriptionClosed

    logger = Logger()
    receiver = Receiver("test-rx", take_all, 0.001, 0.01, logger)
    receiver.start()
    assert closed.wait(30.0)
    receiver.stop()
    assert logger.errors == [] and asked == []
