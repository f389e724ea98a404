"""node_main's shutdown rule: an exception out of the executor is a clean exit only when the
context is going down (a signal), otherwise it propagates (a bug must not exit 0)."""

from __future__ import annotations

import threading

import pytest

import rclpy  # noqa: E402 (a required package: failing to import must fail the suite)

from atomvla_ros.node_main import _shutting_down


@pytest.fixture
def context():
    rclpy.init()
    yield
    rclpy.try_shutdown()


def test_an_error_while_the_context_goes_down_counts_as_shutting_down(context):
    # rclpy's signal handler shuts the context down a moment after the interrupted call raised
    threading.Timer(0.1, rclpy.shutdown).start()
    assert _shutting_down(wait_s=2.0)
    assert not rclpy.ok()


def test_an_error_while_the_context_stays_up_is_not_a_shutdown(context):
    assert not _shutting_down(wait_s=0.1)
    assert rclpy.ok()
