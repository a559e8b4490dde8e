"""Shared test set-up: every test that touches DDS gets its own ROS domain id.

Domain ids are drawn per test (offset by the process id, so that two pytest runs on one
machine do not collide) and discovery stays on loopback: ``ros_domain_id`` from 20..100,
``domain`` from 150..229, away from the 1..101 that ``airbrake bench`` picks for itself
and the launch checks' 144..147, for the tests whose own processes run beside a bench.
"""

import itertools
import os

import pytest

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")

_ids = itertools.count()


@pytest.fixture
def ros_domain_id(monkeypatch) -> int:
    domain = 20 + (os.getpid() * 7 + next(_ids)) % 81
    monkeypatch.setenv("ROS_DOMAIN_ID", str(domain))
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    return domain


@pytest.fixture
def domain(monkeypatch) -> int:
    """A domain of the test's own in 150..229 (see the module docstring)."""
    domain = 150 + (os.getpid() * 7 + next(_ids)) % 80
    monkeypatch.setenv("ROS_DOMAIN_ID", str(domain))
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    return domain


@pytest.fixture
def private_node(request, ros_domain_id):
    """An rclpy node of the test module's name in a context of its own (own domain, see
    ``ros_domain_id``), shut down after the test."""
    import rclpy

    context = rclpy.Context()
    rclpy.init(args=[], context=context)
    node = rclpy.create_node(request.module.__name__.rsplit(".", 1)[-1], context=context)
    yield node
    node.destroy_node()
    context.try_shutdown()
