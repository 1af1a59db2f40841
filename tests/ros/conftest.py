"""Fixtures of the in-process ROS tests: an own ROS_DOMAIN_ID and a private rclpy Context."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
import rclpy
from rclpy.signals import SignalHandlerOptions

from launch_scripts.graph_runner import pick_domain_id


@pytest.fixture
def domain_id(monkeypatch: pytest.MonkeyPatch) -> int:
    """A free ROS_DOMAIN_ID for this test only, discovery limited to this host."""
    d = pick_domain_id()
    monkeypatch.setenv("ROS_DOMAIN_ID", str(d))
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    return d


@pytest.fixture
def ros_context(domain_id: int) -> Iterator[rclpy.Context]:
    """A private, initialised Context on the test's domain (shut down afterwards)."""
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain_id, signal_handler_options=SignalHandlerOptions.NO)
    try:
        yield ctx
    finally:
        ctx.try_shutdown()
