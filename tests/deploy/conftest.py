"""Deploy fixtures (helpers live in deploy_fakes.py)."""

import pytest
from deploy_fakes import free_port


@pytest.fixture
def udp_port() -> int:
    return free_port()
