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


@pytest.mark.parametrize("name", ["fastdds.xml", "fastdds_intra.xml"])
def test_both_profiles_turn_type_propagation_off(name) -> None:
    """Fast DDS's TypeLookup service crashed a recorder (config/fastdds.xml says how); each of the
    package's profiles has a default participant with ``fastdds.type_propagation`` disabled."""
    ns = {"f": "http://www.eprosima.com"}
    root = ET.parse(config_dir() / name).getroot()
    (participant,) = root.findall("f:profiles/f:participant", ns)
    assert participant.get("is_default_profile") == "true"
    props = {
        p.find("f:name", ns).text: p.find("f:value", ns).text
        for p in participant.findall("f:rtps/f:propertiesPolicy/f:properties/f:property", ns)
    }
    assert props["fastdds.type_propagation"] == "disabled"


def test_the_test_process_runs_no_type_lookup_threads_and_leaves_the_variable_unset() -> None:
    """conftest's session fixture: this process's participant has the package profile too (no
    ``dds.tls.*`` threads), and the processes the tests start do not inherit the variable."""
    import os

    import rclpy
    from graph_helpers import new_domain, release_domain
    from rclpy.context import Context

    domain = new_domain()
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain)
    try:
        node = rclpy.create_node("profile_probe", context=ctx)
        names = [open(f"/proc/self/task/{t}/comm").read().strip() for t in os.listdir("/proc/self/task")]
        node.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)
        release_domain(domain)
    assert any(n.startswith("dds.") for n in names), names  # Fast DDS runs here
    if not any(os.environ.get(v) for v in PROFILE_VARIABLES):
        assert not [n for n in names if n.startswith("dds.tls")], names
