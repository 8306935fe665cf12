"""`radar-repr simulate` end to end: bag contents checked with an independent MCAP reader against a
fresh synthesis, ground truth from the bag alone, determinism, and every bad input."""

import json
import math

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from radar_repr_ros.cli.main import main
from radar_repr_ros.config import RadarConfig
from radar_repr_ros.sim.generate import EPOCH_NS, generator_recipe, scenario_simulator
from radar_repr_ros.sim.scenarios import build_scenario
from radar_repr_ros.sim.synth import FrameSimulator

CFG = RadarConfig()


def run_cli(capsys, *argv):
    """(exit status, stdout, stderr) of ``radar-repr argv``; argparse's usage errors exit via
    SystemExit."""
    try:
        rc = main(list(argv))
    except SystemExit as exc:
        rc = exc.code
    out, err = capsys.readouterr()
    return rc, out, err


def decode_mcap(bag_dir):
    (mcap_path,) = bag_dir.glob("*.mcap")
    msgs = {}
    with open(mcap_path, "rb") as fh:
        for _schema, channel, message, ros_msg in make_reader(
            fh, decoder_factories=[DecoderFactory()]
        ).iter_decoded_messages():
            msgs.setdefault(channel.topic, []).append((message.log_time, ros_msg))
    return msgs


@pytest.fixture(scope="module")
def target_bag(tmp_path_factory):
    out = tmp_path_factory.mktemp("sim") / "target3"
    assert (
        main(
            [
                "simulate",
                "--scenario",
                "target",
                "--frames",
                "3",
                "--seed",
                "5",
                "--out",
                str(out),
                "--quiet",
            ]
        )
        == 0
    )
    return out


def test_bag_holds_exactly_the_synthesized_frames(target_bag):
    msgs = decode_mcap(target_bag)
    setup, sim, stamp_err = scenario_simulator("target", 3, 5, CFG)  # the default realism: lab
    assert np.all((stamp_err >= 0) & (stamp_err < 0.1)) and np.any(
        stamp_err > 0
    )  # logging latency
    frames = msgs["/radar/adc"]
    assert len(frames) == 3
    for k, (log_ns, img) in enumerate(frames):
        expected, _, _ = sim.frame(k)
        assert (
            img.encoding == "16SC2"
            and img.height == 128 * 8
            and img.width == 256
            and img.step == 1024
        )
        assert img.header.frame_id == "radar_link"
        stamp = img.header.stamp.sec * 10**9 + img.header.stamp.nanosec
        assert (
            stamp
            == EPOCH_NS + round((setup.first_frame_time_s + 0.2 * k + stamp_err[k]) * 1e9)
            == log_ns
        )
        got = np.frombuffer(bytes(img.data), dtype="<i2").reshape(128, 8, 256, 2)
        np.testing.assert_array_equal(got, expected)
    ((_, cfg_msg),) = msgs["/radar/config"]
    assert RadarConfig.from_json(cfg_msg.data) == CFG
    ((_, scene_msg),) = msgs["/scene"]
    scene = json.loads(scene_msg.data)
    assert scene.pop("generator") == generator_recipe("target", 3, 5)
    assert scene == json.loads(json.dumps(setup.scene.to_dict()))
    assert scene["target"] == "corner_reflector"
    ((_, tf),) = msgs["/tf_static"]
    t = tf.transforms[0]
    assert (t.header.frame_id, t.child_frame_id) == ("base_link", "radar_link")
    assert [
        t.transform.translation.x,
        t.transform.translation.y,
        t.transform.translation.z,
    ] == pytest.approx(setup.scene.radar_mount.translation.tolist())


def test_mocap_stream_is_100hz_with_millimetre_noise(target_bag):
    msgs = decode_mcap(target_bag)
    poses = msgs["/mocap/pose"]
    stamps = np.array([p.header.stamp.sec * 10**9 + p.header.stamp.nanosec for _, p in poses])
    assert np.median(np.diff(stamps)) == pytest.approx(1e7, rel=1e-3)  # 100 Hz
    assert all(p.header.frame_id == "mocap" for _, p in poses)
    setup = build_scenario("target", 3, 5, CFG)
    t = (stamps - EPOCH_NS) / 1e9
    pos = np.array([[p.pose.position.x, p.pose.position.y, p.pose.position.z] for _, p in poses])
    err = pos - setup.trajectory.position(t)
    assert 0.5e-3 < err.std() < 2e-3  # ~1 mm noise


def test_ground_truth_from_the_bag_alone(target_bag):
    """Target distance and angle from the bag's poses + scene match the trajectory to
    millimetres."""
    from radar_repr_ros.bag.reader import RadarBagReader
    from radar_repr_ros.sim.scene import radar_poses
    from radar_repr_ros.tasks.ground_truth import ground_truth

    with RadarBagReader(target_bag) as reader:
        stamps = np.array([s for s, _ in reader.iter_frames(complex_=False)])
        pose_ns, pos, quat = reader.read_poses()
        gt = ground_truth(pose_ns, pos, quat, stamps, reader.scene, reader.config)
    setup = build_scenario("target", 3, 5, CFG)
    t_mid = (stamps - EPOCH_NS) / 1e9 + CFG.active_frame_time_s / 2
    origin, rot = radar_poses(
        setup.trajectory.position(t_mid),
        setup.trajectory.quaternion(t_mid),
        setup.scene.radar_mount,
    )
    truth_dist = np.linalg.norm(origin, axis=1)  # reflector at the MOCAP origin
    in_radar = np.einsum("fji,fj->fi", rot, -origin)
    truth_angle = np.arctan2(in_radar[:, 1], in_radar[:, 0])
    np.testing.assert_allclose(gt["target_distance"], truth_dist, atol=3e-3)
    np.testing.assert_allclose(gt["target_angle"], truth_angle, atol=math.radians(0.5))
    # the scenario promise: 0.5-4.5 m and +-45 deg (plus hover noise)
    assert np.all((truth_dist > 0.3) & (truth_dist < 4.8))
    assert np.all(np.abs(truth_angle) < math.radians(52))


def test_same_seed_identical_bytes_other_seed_differs(tmp_path, target_bag):
    again = tmp_path / "again"
    other = tmp_path / "other"
    assert (
        main(
            [
                "simulate",
                "--scenario",
                "target",
                "--frames",
                "3",
                "--seed",
                "5",
                "--out",
                str(again),
                "--quiet",
            ]
        )
        == 0
    )
    assert (
        main(
            [
                "simulate",
                "--scenario",
                "target",
                "--frames",
                "3",
                "--seed",
                "6",
                "--out",
                str(other),
                "--quiet",
            ]
        )
        == 0
    )
    a = [bytes(m.data) for _, m in decode_mcap(target_bag)["/radar/adc"]]
    b = [bytes(m.data) for _, m in decode_mcap(again)["/radar/adc"]]
    c = [bytes(m.data) for _, m in decode_mcap(other)["/radar/adc"]]
    assert a == b
    assert all(x != y for x, y in zip(a, c, strict=True))


def test_wall_scenario_kinematics():
    setup = build_scenario("wall", 150, 0, CFG)
    t = np.arange(1.0, 31.0, 0.01)
    v = setup.trajectory.velocity(t)
    speed = np.linalg.norm(v[:, :2], axis=1)
    assert 0.8 <= speed.max() <= 1.6  # forward speeds up to ~1.5 m/s
    yaw = setup.trajectory.euler_at(t)[:, 2]
    assert np.ptp(yaw) > math.pi * 0.9  # at least one U-turn
    x = setup.trajectory.position(t)[:, 0]
    assert np.all(np.abs(x) < 4.2)  # never into the walls at +-5 m
    # hand-flown (lab): the same legs, held tens of degrees off the perpendicular
    lab = build_scenario("wall", 150, 0, CFG, realism="lab")
    np.testing.assert_array_equal(lab.trajectory.position(t), setup.trajectory.position(t))
    off = np.degrees(np.abs(np.angle(np.exp(1j * (lab.trajectory.euler_at(t)[:, 2] - yaw)))))
    assert 8 < np.median(off) < 40 and off.max() < 70


@pytest.mark.parametrize(
    "argv, words",
    [
        (
            ["simulate", "--scenario", "corridor", "--out", "{tmp}/x"],
            "unknown scenario 'corridor'",
        ),
        (
            ["simulate", "--scenario", "wall", "--frames", "0", "--out", "{tmp}/x"],
            "--frames must be >= 1",
        ),
        (["simulate", "--scenario", "wall", "--out", "{tmp}/exists"], "exists"),
        (
            ["simulate", "--scenario", "wall", "--out", "{tmp}/x", "--config", "{tmp}/bad.json"],
            "beyond the ramp end",
        ),
        (
            [
                "simulate",
                "--scenario",
                "wall",
                "--out",
                "{tmp}/x",
                "--config",
                "{tmp}/missing.json",
            ],
            "No such file",
        ),
        (
            ["simulate", "--scenario", "wall", "--out", "{tmp}/x", "--disable", "gravity"],
            "unknown effect 'gravity'",
        ),
        (["simulate", "--scenario", "wall"], "required: --out"),
        (["info", "{tmp}/nope"], "nope"),
    ],
)
def test_bad_input_gives_one_line_and_exit_2(tmp_path, capsys, argv, words):
    (tmp_path / "exists").mkdir()
    (tmp_path / "exists" / "keep.txt").write_text("user data")
    (tmp_path / "bad.json").write_text(json.dumps({"num_samples": 512}))
    argv = [a.replace("{tmp}", str(tmp_path)) for a in argv]
    rc, _, err = run_cli(capsys, *argv)
    assert rc == 2
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("radar-repr: error:") and words in lines[0], err
    assert "Traceback" not in err
    assert not (tmp_path / "x").exists()  # nothing half-written
    assert (tmp_path / "exists" / "keep.txt").read_text() == "user data"


def test_interrupted_simulation_leaves_no_bag(tmp_path, monkeypatch):
    from radar_repr_ros.sim import generate

    calls = {"n": 0}
    original = FrameSimulator.frame

    def failing(self, k):
        calls["n"] += 1
        if calls["n"] == 2:
            raise KeyboardInterrupt
        return original(self, k)

    monkeypatch.setattr(FrameSimulator, "frame", failing)
    with pytest.raises(KeyboardInterrupt):
        generate.simulate_bag("wall", 4, 0, tmp_path / "partial")
    assert list(tmp_path.iterdir()) == []  # neither the bag nor its temporary sibling remains


def test_aisles_scenario_stays_in_the_aisles():
    setup = build_scenario("aisles", 150, 4, CFG)
    t = np.arange(1.0, 31.0, 0.05)
    p = setup.trajectory.position(t)
    faces = [pl for pl in setup.scene.planes if pl.kind == "shelf" and "face" in pl.name]
    widths = {
        round(abs(a.center[1] - b.center[1]), 3)
        for a in faces
        for b in faces
        if a.normal[1] * b.normal[1] < 0 and 0 < (b.center[1] - a.center[1]) * a.normal[1] < 2.5
    }
    assert widths and all(1.4 <= w <= 1.8 for w in widths)  # narrow aisles between the shelf faces
    for face in faces:
        rel = p - face.center
        alongside = np.abs(rel[:, 0]) <= face.half_extent[0]
        clearance = np.abs(rel[:, 1])
        assert clearance[alongside].min() > 0.3, face.name


def test_demo_remakes_bags_from_another_recipe(tmp_path, monkeypatch, capsys):
    from radar_repr_ros.bag.reader import RadarBagReader
    from radar_repr_ros.cli import demo

    monkeypatch.setattr(demo, "DEMO_BAGS", {"demo_target": ("target", 2, 1)})
    assert (
        main(
            [
                "simulate",
                "--scenario",
                "target",
                "--frames",
                "2",
                "--seed",
                "9",
                "--out",
                str(tmp_path / "demo_target"),
                "--quiet",
            ]
        )
        == 0
    )
    demo.ensure_demo_bags(tmp_path, quiet=True)
    assert "another simulator version or recipe" in capsys.readouterr().err
    with RadarBagReader(tmp_path / "demo_target") as reader:
        assert reader.scene["generator"]["seed"] == 1
    mtime = (tmp_path / "demo_target" / "metadata.yaml").stat().st_mtime_ns
    demo.ensure_demo_bags(tmp_path, quiet=True)  # up to date: kept as it is
    assert (tmp_path / "demo_target" / "metadata.yaml").stat().st_mtime_ns == mtime
