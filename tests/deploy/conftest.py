"""Deploy fixtures (helpers live in deploy_fakes.py)."""

import os

import pytest
from deploy_fakes import free_port


@pytest.fixture
def udp_port() -> int:
    return free_port()


@pytest.fixture
def loopback_ros(monkeypatch):
    """ROS 2 discovery on this machine only, in a domain of this test process."""
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    monkeypatch.setenv("ROS_DOMAIN_ID", str(100 + os.getpid() % 100))
