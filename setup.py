"""ament_python package radar_repr_ros (colcon build / pip install -e .)."""
import os
from glob import glob

from setuptools import find_packages, setup

package_name = "radar_repr_ros"


def data_files():
    files = [
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
    ]
    launch = glob("launch/*.py")
    if launch:
        files.append((os.path.join("share", package_name, "launch"), launch))
    return files


setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*"]),
    data_files=data_files(),
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="radar_repr_ros developers",
    maintainer_email="radar-repr-ros@example.org",
    description="Learned FMCW radar representations for indoor drones: simulator, DSP, VAEs and ROS 2 nodes.",
    license="Apache-2.0",
    tests_require=["pytest"],
    entry_points={
        "console_scripts": [
            "radar-repr = radar_repr_ros.cli.main:main",
        ],
    },
)
