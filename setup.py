"""ament_python package set-up: console scripts for every executable, config under share/."""

import importlib.util
from glob import glob
from pathlib import Path

from setuptools import find_packages, setup

PACKAGE = "pendulum_ros"
HERE = Path(__file__).resolve().parent

# The executable table lives in pendulum_ros/__main__.py (python -m pendulum_ros NAME uses it too).
_spec = importlib.util.spec_from_file_location("_pendulum_main", HERE / PACKAGE / "__main__.py")
_main = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_main)
console_scripts = [
    f"{name} = {target if ':' in target else target + ':main'}" for name, target in sorted(_main.EXECUTABLES.items())
]

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", sorted(glob("config/*.yaml") + glob("config/*.xml") + glob("config/*.json"))),
        (f"share/{PACKAGE}/urdf", sorted(glob("urdf/*.urdf"))),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="pendulum_ros developers",
    maintainer_email="pendulum-ros@users.noreply.github.com",
    description="Identification, swing-up and balance of a cart-pole and a rotary pendulum as a ROS 2 graph.",
    license="BSD-3-Clause",
    python_requires=">=3.10",
    tests_require=["pytest"],
    entry_points={"console_scripts": console_scripts},
)
