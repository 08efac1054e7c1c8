import pytest

from vdock.config import Config


@pytest.fixture
def cfg() -> Config:
    return Config()
