"""The shipped URDFs are what the generator writes from config/*.yaml; joints, limits and kinematics match."""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from pendulum_ros.params import SYSTEMS, load_system
from pendulum_ros.plant.geometry import RigGeometry, urdf

URDF_DIR = Path(__file__).resolve().parent.parent / "urdf"


@pytest.mark.parametrize("system", SYSTEMS)
def test_shipped_urdf_is_current(system) -> None:
    assert (URDF_DIR / f"{system}.urdf").read_text() == urdf(load_system(system)), "run scripts/write_urdf.py"


def _rot(axis: np.ndarray, angle: float) -> np.ndarray:
    a = axis / np.linalg.norm(axis)
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * k @ k


def _vec(text: str) -> np.ndarray:
    return np.array([float(v) for v in text.split()])


def _forward(root: ET.Element, q: dict[str, float]) -> np.ndarray:
    """The tip of the pendulum rod (world frame) for joint values ``q`` (URDF joint semantics, rpy = 0)."""
    joints = {j.get("name"): j for j in root.findall("joint")}
    R, x = np.eye(3), np.zeros(3)
    for name in ("cart", "arm", "pendulum"):
        if name not in joints:
            continue
        j = joints[name]
        assert _vec(j.find("origin").get("rpy")).tolist() == [0, 0, 0]
        x = x + R @ _vec(j.find("origin").get("xyz"))
        axis = _vec(j.find("axis").get("xyz"))
        if j.get("type") == "prismatic":
            x = x + R @ axis * q[name]
        else:
            R = R @ _rot(axis, q[name])
    rod = next(link for link in root.findall("link") if link.get("name") == "pendulum_link")
    length = float(rod.find("visual/geometry/cylinder").get("length"))
    centre = _vec(rod.find("visual/origin").get("xyz"))
    assert centre == pytest.approx([0, 0, -length / 2])
    return x + R @ np.array([0.0, 0.0, -length])


@pytest.mark.parametrize("system", SYSTEMS)
def test_joints_limits_and_kinematics(system) -> None:
    rig = load_system(system)
    geo = RigGeometry.from_rig(rig)
    root = ET.fromstring(urdf(rig))
    joints = {j.get("name"): j for j in root.findall("joint")}
    assert list(joints) == list(rig.joints)  # the names joint_states carries
    pos, pend = joints[rig.joints[0]], joints[rig.joints[1]]
    assert pos.get("type") == ("prismatic" if system == "linear" else "revolute")
    assert pend.get("type") == "continuous" and pend.find("limit") is None
    lim = pos.find("limit")
    assert float(lim.get("lower")) == pytest.approx(-rig.travel_limit, rel=1e-8)
    assert float(lim.get("upper")) == pytest.approx(rig.travel_limit, rel=1e-8)
    assert float(lim.get("velocity")) == pytest.approx(rig.model.K / rig.model.b, rel=1e-8)
    links = {link.get("name") for link in root.findall("link")}
    assert {j.find("parent").get("link") for j in joints.values()} | {
        j.find("child").get("link") for j in joints.values()
    } == links
    # the URDF moves the pendulum's tip where the animation (and the conventions) put the bob
    for p, phi in ((0.0, 0.0), (0.2, math.pi), (0.4, math.pi / 2), (-1.0, -0.7), (2.5, 2.0)):
        p = p if system == "rotary" else p / 4
        tip = _forward(root, {rig.joints[0]: p, "pendulum": phi})
        bx, by, bz = geo.bob(p, phi)
        if system == "linear":
            assert (tip[0], tip[2]) == pytest.approx((bx, bz), abs=1e-6)
        else:
            assert tip == pytest.approx((bx, by, bz), abs=1e-6)


def test_urdf_uses_the_rig_file_given(tmp_path) -> None:
    text = (Path(load_system("linear").source)).read_text().replace("travel_limit: 1.0", "travel_limit: 0.4")
    path = tmp_path / "short.yaml"
    path.write_text(text)
    root = ET.fromstring(urdf(load_system("linear", path)))
    lim = root.find("joint[@name='cart']/limit")
    assert (lim.get("lower"), lim.get("upper")) == ("-0.4", "0.4")
    assert "short.yaml" in urdf(load_system("linear", path))
