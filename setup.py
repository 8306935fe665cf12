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
    for folder, pattern in (
        ("launch", "launch/*.launch.py"),
        ("params", "params/*.yaml"),
        ("configs", "configs/*.cfg"),
        ("foxglove", "foxglove/*.json"),
    ):
        found = sorted(glob(pattern))
        if found:
            files.append((os.path.join("share", package_name, folder), found))
    return files


#: the ROS 2 nodes: console scripts installed into lib/radar_repr_ros (setup.cfg), where
#: `ros2 run radar_repr_ros <node>` looks for them
NODES = (
    "replay_node",
    "capture_node",
    "dsp_node",
    "encoder_node",
    "task_node",
    "baseline_node",
    "evaluator_node",
    "viz_node",
    "recorder_node",
)


setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*"]),
    data_files=data_files(),
    # the shipped model weights (radar_repr_ros/weights/, see radar_repr_ros.models.paths)
    package_data={
        package_name: [
            "weights/*.safetensors",
            "weights/*.json",
            "weights/*.md",
            "nodes/fastdds_profiles.xml",
        ]
    },
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="radar_repr_ros developers",
    maintainer_email="radar-repr-ros@example.org",
    description="Learned FMCW radar representations for indoor drones: simulator, DSP, VAEs and "
    "ROS 2 nodes.",
    license="Apache-2.0",
    tests_require=["pytest"],
    entry_points={
        "console_scripts": [
            "radar-repr = radar_repr_ros.cli.main:main",
        ]
        + [f"{node} = radar_repr_ros.nodes.{node}:main" for node in NODES],
    },
)
