"""`ros2 run radar_repr_ros <exe>` compatibility: colcon build the package and resolve its
executables the way ros2run does (ament_index_python: package prefix + lib/<package>/), then
start the installed encoder_node and feed it one ADC frame."""

import json
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from helpers.graph import isolate_ros_domain
from helpers.package import setup_nodes

# A DDS domain of our own: other test sessions on this machine must not see our topics, nor we
# theirs.
isolate_ros_domain()
ROOT = Path(__file__).resolve().parents[1]
colcon = shutil.which("colcon", path=str(Path(sys.executable).parent)) or shutil.which("colcon")
NODES = setup_nodes()


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """(install prefix, environment as setup.bash would arrange it) of a colcon build of a copy."""
    if colcon is None:
        pytest.skip("colcon-core is a test dependency (requirements/test.txt)")
    tmp_path = tmp_path_factory.mktemp("colcon")
    src = tmp_path / "src" / "radar_repr_ros"
    src.parent.mkdir(parents=True)
    ignore = shutil.ignore_patterns(
        ".venv", ".git", "bags", "build", "install", "log", "__pycache__", "*.egg-info", "reports"
    )
    shutil.copytree(ROOT, src, ignore=ignore)
    env = dict(os.environ)
    proc = subprocess.run(
        [colcon, "build", "--base-paths", "src"],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=240,
    )
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    prefix = tmp_path / "install" / "radar_repr_ros"
    env["AMENT_PREFIX_PATH"] = str(prefix)
    site = next((prefix / "lib").glob("python3*/site-packages"))
    env["PYTHONPATH"] = str(site) + os.pathsep + env.get("PYTHONPATH", "")
    return prefix, env


def test_colcon_build_installs_executables_where_ros2_run_finds_them(installed):
    prefix, env = installed
    # what `ros2 run` does: find the package prefix through the ament index, then lib/<pkg>/<exe>
    code = (
        "import sys; from ament_index_python.packages import get_package_prefix; "
        "print(get_package_prefix('radar_repr_ros'))"
    )
    found = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=60
    )
    assert found.returncode == 0, found.stderr
    assert Path(found.stdout.strip().splitlines()[-1]) == prefix
    for exe in ("radar-repr",) + NODES:
        path = prefix / "lib" / "radar_repr_ros" / exe
        assert path.is_file() and os.access(path, os.X_OK), exe
    share = prefix / "share" / "radar_repr_ros"
    assert (share / "package.xml").is_file()
    assert sorted(p.name for p in (share / "params").glob("*.yaml")) == sorted(
        f"{n}.yaml" for n in NODES
    )
    assert (share / "launch" / "radar_pipeline.launch.py").is_file()
    # the TI .cfg of the paper's Table I (docs/ti_cfg.md), next to the params
    assert (share / "configs" / "iwr1443_table1.cfg").read_bytes() == (
        ROOT / "configs" / "iwr1443_table1.cfg"
    ).read_bytes()
    # the shipped weights, where the installed loaders look for them
    weights = next((prefix / "lib").glob("python3*/site-packages")) / "radar_repr_ros" / "weights"
    shipped = {p.name for p in (ROOT / "radar_repr_ros" / "weights").iterdir() if p.is_file()}
    assert "rd_ra_encoder.safetensors" in shipped
    assert {p.name for p in weights.iterdir()} >= shipped
    # the Foxglove layout, where the README and viz_node's log say it is
    layout = share / "foxglove" / "radar_repr.json"
    assert json.loads(layout.read_text())["content"]["type"] == "split"
    # the installed script runs (with the built package on the path, as setup.bash would arrange)
    run = subprocess.run(
        [sys.executable, str(prefix / "lib" / "radar_repr_ros" / "radar-repr"), "--help"],
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
        cwd=prefix,
    )
    assert run.returncode == 0 and "simulate" in run.stdout


@pytest.mark.ros
@pytest.mark.compile
def test_installed_encoder_node_publishes_a_latent_for_one_adc_frame(installed, tmp_path):
    rclpy = pytest.importorskip("rclpy")
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.task import Future
    from sensor_msgs.msg import Image
    from std_msgs.msg import String

    from radar_repr_ros import codec
    from radar_repr_ros import interfaces as itf
    from radar_repr_ros.config import RadarConfig
    from radar_repr_ros.models.testing import tiny_weights
    from radar_repr_ros.nodes._ros import qos, topic_qos

    prefix, env = installed
    enc_path, _ = tiny_weights(tmp_path, "rd_ra")  # the default model, both maps from the ADC
    cfg = RadarConfig()
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node("feeder", context=ctx)
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(node)
    proc = None
    try:
        # evaluation QoS is transient-local: the frame published before the node starts still
        # reaches it
        node.create_publisher(String, itf.TOPIC_CONFIG, qos(itf.LATCHED)).publish(
            String(data=cfg.to_json())
        )
        adc = node.create_publisher(
            Image, itf.TOPIC_ADC, topic_qos(itf.TOPIC_ADC, True, role="publisher")
        )
        iq = np.random.default_rng(0).integers(-300, 300, cfg.cube_shape + (2,), dtype=np.int16)
        frame = codec.fill_image(Image(), codec.adc_image_fields(iq))
        frame.header.stamp.sec, frame.header.stamp.nanosec, frame.header.frame_id = (
            7,
            123,
            cfg.frame_id,
        )
        adc.publish(frame)
        future = Future(executor=executor)
        node.create_subscription(
            Image,
            itf.TOPIC_LATENT,
            lambda m: future.done() or future.set_result(m),
            topic_qos(itf.TOPIC_LATENT, True, role="subscriber"),
        )
        exe = prefix / "lib" / "radar_repr_ros" / "encoder_node"
        proc = subprocess.Popen(
            [
                str(exe),
                "--ros-args",
                "-p",
                "input:=adc",
                "-p",
                "evaluation:=true",
                "-p",
                f"weights:={enc_path}",
            ],
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        executor.spin_until_future_complete(future, timeout_sec=120)
        assert future.done(), "no latent from the installed encoder_node"
        msg = future.result()
        assert (msg.header.stamp.sec, msg.header.stamp.nanosec, msg.header.frame_id) == (
            7,
            123,
            "radar_link",
        )
        mean, std = codec.decode_latent(msg)
        assert mean.shape == (32,) and np.isfinite(mean).all() and np.all(std > 0)
    finally:
        if proc is not None:
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                proc.kill()
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
    assert proc.returncode == 0, proc.stdout.read()[-2000:]
