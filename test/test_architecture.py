"""Import structure of the package (read with ast, nothing is imported): no import cycle between
modules, no private name used across modules, rclpy (and the message packages) only under
``nodes/``.  The rules are in
radar_repr_ros/devtools/import_graph.py; ``python scripts/arch_report.py`` prints the full report.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from radar_repr_ros.devtools import import_graph

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def analysis() -> import_graph.Analysis:
    return import_graph.scan(ROOT)


def test_no_module_import_cycles(analysis):
    cycles = import_graph.module_cycles(analysis)
    succ = import_graph.module_graph(analysis)
    lines = []
    for c in cycles:
        lines.append(" -> ".join(import_graph.shortest_cycle(c, succ)))
        lines += [
            f"    {e.path}:{e.line}: imports {e.target}"
            for e in import_graph.edges_within(analysis, c)
        ]
    assert not cycles, f"{len(cycles)} import cycle(s) between modules:\n" + "\n".join(lines)


def test_no_private_cross_module_imports(analysis):
    uses = import_graph.private_uses(analysis)
    assert not uses, (
        f"{len(uses)} private name(s) used across modules (give them a public name, or a neutral "
        "public home):\n" + "\n".join(f"    {u}" for u in uses)
    )


def _write(root: Path, rel: str, text: str) -> None:
    path = root / rel
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text, encoding="utf-8")


def test_analysis_finds_a_planted_cycle_and_private_uses(tmp_path):
    """The checks above can fail: a fake package with one of each offence."""
    _write(tmp_path, "fake/__init__.py", "")
    _write(tmp_path, "fake/a.py", "from fake.b import _helper, public\n")
    _write(tmp_path, "fake/b.py", "def public():\n    import fake.a as a\n    return a._state\n")
    _write(
        tmp_path,
        "fake/c.py",
        "from typing import TYPE_CHECKING\n"
        "if TYPE_CHECKING:\n    import fake.d\n"
        "from fake.sub import _impl\n",
    )
    _write(tmp_path, "fake/d.py", "import fake.c\n")  # c -> d only for the type checker
    _write(tmp_path, "fake/sub/__init__.py", "from . import _impl\n")  # same folder: allowed
    _write(tmp_path, "fake/sub/_impl.py", "def _x():\n    return 1\n")

    a = import_graph.scan(tmp_path, package="fake")

    assert import_graph.module_cycles(a) == [["fake.a", "fake.b"]]  # not c <-> d
    found = {(u.path, u.target, u.name, u.kind) for u in import_graph.private_uses(a)}
    assert found == {
        ("fake/a.py", "fake.b", "_helper", "import"),
        ("fake/b.py", "fake.a", "_state", "attribute"),
        ("fake/c.py", "fake.sub._impl", None, "private module"),
    }
    # the allow-list mechanism: skipping a file drops what starts or ends there
    assert import_graph.module_cycles(a, skip=lambda p: p == "fake/b.py") == []
    assert not import_graph.private_uses(a, skip=lambda p: p.startswith("fake/"))


def test_only_nodes_import_rclpy():
    """DEVELOPERS.md: nothing outside ``nodes/`` imports rclpy (or a message package).  Before:
    ``cli/cmd_pipeline.py`` (ExternalShutdownException) and ``bench/graph_bench.py`` (the bench's
    own node) did; their rclpy now lives in nodes/graph.py and nodes/bench_probe.py."""
    found = import_graph.foreign_imports(
        ROOT, import_graph.is_ros_module, allowed=lambda p: p.startswith("radar_repr_ros/nodes/")
    )
    assert not found, (
        f"{len(found)} ROS import(s) outside radar_repr_ros/nodes/ (move them into a function "
        "there):\n" + "\n".join(f"    {f}" for f in found)
    )


def test_layer_check_finds_planted_ros_imports(tmp_path):
    """The check above can fail: a fake package with ROS imports inside and outside nodes/."""
    _write(tmp_path, "fake/__init__.py", "")
    _write(tmp_path, "fake/nodes/__init__.py", "")
    _write(tmp_path, "fake/nodes/n.py", "import rclpy\nfrom std_msgs.msg import String\n")
    _write(tmp_path, "fake/cli/__init__.py", "")
    _write(
        tmp_path,
        "fake/cli/c.py",
        "import numpy\nfrom . import rclpy_free\n"  # neither counts
        "def run():\n    from rclpy.executors import ExternalShutdownException\n",
    )
    _write(
        tmp_path,
        "fake/bench.py",
        "import importlib\nfrom typing import TYPE_CHECKING\n"
        "if TYPE_CHECKING:\n    from my_robot_msgs.msg import Thing\n"
        "importlib.import_module('sensor_msgs.msg')\nimport rosbags\n",
    )

    found = import_graph.foreign_imports(
        tmp_path,
        import_graph.is_ros_module,
        allowed=lambda p: p.startswith("fake/nodes/"),
        package="fake",
    )

    assert {(f.path, f.line, f.module) for f in found} == {
        ("fake/cli/c.py", 4, "rclpy.executors"),
        ("fake/bench.py", 4, "my_robot_msgs.msg"),
        ("fake/bench.py", 5, "sensor_msgs.msg"),
    }
