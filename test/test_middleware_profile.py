"""Every process of the package loads config/fastdds.xml unless the user names a profile of their own
(the behaviour it buys, a stalled recorder repaired in time, is test_recorder.py's frozen-recorder test)."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import pytest

from pendulum_ros.nodes.common import PROFILE_VARIABLES, middleware_profile
from pendulum_ros.params import config_dir


@pytest.fixture
def clean_env(monkeypatch):
    for var in PROFILE_VARIABLES:
        monkeypatch.delenv(var, raising=False)
    return monkeypatch


def test_the_package_profile_is_set_when_the_user_has_none(clean_env) -> None:
    import os

    path = middleware_profile()
    assert path == str(config_dir() / "fastdds.xml")
    assert os.environ["FASTDDS_DEFAULT_PROFILES_FILE"] == path
    ns = {"f": "http://www.eprosima.com"}
    writer = ET.parse(path).getroot().find("f:profiles/f:data_writer", ns)
    assert writer.get("is_default_profile") == "true"
    period = writer.find("f:times/f:heartbeat_period", ns)
    assert int(period.find("f:sec", ns).text) + int(period.find("f:nanosec", ns).text) * 1e-9 == pytest.approx(0.05)


@pytest.mark.parametrize("var", PROFILE_VARIABLES)
def test_a_profile_of_the_users_own_is_kept(clean_env, var) -> None:
    import os

    clean_env.setenv(var, "/somewhere/mine.xml")
    assert middleware_profile() == "/somewhere/mine.xml"
    assert os.environ.get("FASTDDS_DEFAULT_PROFILES_FILE", "") in ("", "/somewhere/mine.xml")
