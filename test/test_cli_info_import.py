"""`radar-repr info` and `radar-repr import-h5` through the CLI entry point."""

from __future__ import annotations

import json

import numpy as np
import pytest
from helpers.bags import CFG, FRAME_STAMPS, MOUNT, SCENE, expected_int16, make_bad_bags, write_bag
from helpers.h5 import T, quantized, sequence_data, write_h5

from radar_repr_ros.bag.reader import RadarBagReader
from radar_repr_ros.cli.main import main


@pytest.fixture(scope="module")
def good_bag(tmp_path_factory):
    path = tmp_path_factory.mktemp("cli") / "bag"
    cubes, poses, _clipped = write_bag(path)
    return path, cubes, poses


def one_error_line(capsys, argv):
    rc = main(argv)
    err = capsys.readouterr().err
    lines = err.splitlines()
    assert rc == 2, err
    assert len(lines) == 1, err
    assert lines[0].startswith("radar-repr: error: ")
    assert "Traceback" not in err
    return lines[0]


def test_info_text(good_bag, capsys):
    path, _, (p_stamps, _, _) = good_bag
    assert main(["info", str(path)]) == 0
    out = capsys.readouterr().out
    lines = {line.split()[0]: line for line in out.splitlines() if line.startswith("  /")}
    assert set(lines) == {"/radar/adc", "/radar/config", "/scene", "/mocap/pose", "/tf_static"}
    assert lines["/radar/adc"].split()[1:3] == ["sensor_msgs/msg/Image", "4"]
    assert lines["/mocap/pose"].split()[1:3] == [
        "geometry_msgs/msg/PoseStamped",
        str(len(p_stamps)),
    ]
    assert "transient_local" in lines["/radar/config"]
    assert "chunk compression zstd" in out
    assert "4 of 8 x 8 x 32 (C x V x S), 5.000 Hz measured, 5 Hz configured" in out
    duration = (p_stamps[-1] - p_stamps[0]) / 1e9
    assert f"duration:   {duration:.3f} s" in out
    assert "range_resolution_m = 0.584595" in out  # derived value of the reduced config
    assert "num_chirps = 8" in out
    assert "scene:      name=corridor, seed=7, planes=1, points=2" in out
    assert "radar mount: base_link -> radar_link, translation [0.1, -0.02, 0.05] m" in out


def test_info_json(good_bag, capsys):
    path, _, (p_stamps, _, _) = good_bag
    assert main(["info", str(path), "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["frame_count"] == 4 and s["frame_rate_hz"] == pytest.approx(5.0)
    assert s["topics"]["/radar/adc"] == {
        "type": "sensor_msgs/msg/Image",
        "count": 4,
        "qos": ["reliable, volatile, keep_last 10"],
    }
    assert s["topics"]["/mocap/pose"]["count"] == len(p_stamps)
    assert s["config"] == json.loads(CFG.to_json())
    assert s["derived"]["range_resolution_m"] == pytest.approx(CFG.range_resolution_m)
    assert s["derived"]["max_velocity_mps"] == pytest.approx(CFG.max_velocity_mps)
    assert s["scene"]["name"] == SCENE["name"] and s["scene"]["seed"] == SCENE["seed"]
    assert s["radar_mount"] == MOUNT
    assert s["start_ns"] == int(p_stamps[0]) and s["end_ns"] == int(p_stamps[-1])
    assert s["chunk_compression"] == ["zstd"]


def test_info_bad_bags_one_line(tmp_path, capsys):
    bags = make_bad_bags(tmp_path)
    expected = {
        "missing": "does not exist",
        "not_a_bag": "is not a rosbag2 bag",
        "truncated": "truncated or corrupt",
        "wrong_type": "topic /radar/adc has type std_msgs/msg/String",
        "no_config": "has no /radar/config message",
    }
    for name, text in expected.items():
        line = one_error_line(capsys, ["info", str(bags[name])])
        assert text in line, (name, line)


def test_import_h5_cli_round_trip(tmp_path, capsys):
    radar, pose, t = sequence_data()
    src = tmp_path / "pool"
    src.mkdir()
    write_h5(src / "7.h5", {"iwr1443": radar, "optitrack": pose, "clock_s": t})
    cfg_file = tmp_path / "radar.json"
    cfg_file.write_text(CFG.to_json())
    out = tmp_path / "bag"
    rc = main(
        [
            "import-h5",
            str(src),
            str(out),
            "--config",
            str(cfg_file),
            "--sequence",
            "7",
            "--keys",
            "radar=iwr1443,pose=optitrack,stamp=clock_s",
        ]
    )
    captured = capsys.readouterr()
    assert rc == 0, captured.err
    assert f"{T} frames, {T} poses, 1 I/Q values clipped" in captured.out
    with RadarBagReader(out) as r:
        assert r.config == CFG
        frames = list(r.iter_frames(complex_=False))
        assert [s for s, _ in frames] == np.rint(t * 1e9).astype(np.int64).tolist()
        for (_, iq), cube in zip(frames, radar, strict=True):
            np.testing.assert_array_equal(iq, quantized(cube))
        s, p, q = r.read_poses()
        np.testing.assert_array_equal(p, pose[:, :3])
        np.testing.assert_array_equal(q, pose[:, 3:])
    # and `info` reads the imported bag
    assert main(["info", str(out), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["scene"]["name"] == "7"

    # existing output: one line
    line = one_error_line(
        capsys,
        [
            "import-h5",
            str(src),
            str(out),
            "--config",
            str(cfg_file),
            "--keys",
            "radar=iwr1443,pose=optitrack,stamp=clock_s",
            "--no-progress",
        ],
    )
    assert "exists" in line
    # missing key: one line listing the available keys
    line = one_error_line(
        capsys,
        ["import-h5", str(src), str(tmp_path / "b2"), "--config", str(cfg_file), "--no-progress"],
    )
    assert "no radar dataset found" in line
    assert (
        "available: clock_s (4,) float64, iwr1443 (4, 8, 8, 32) complex64,"
        " optitrack (4, 7) float64" in line
    )
    # wrong shape (default Table I config does not fit the reduced cube): one line
    line = one_error_line(
        capsys,
        [
            "import-h5",
            str(src),
            str(tmp_path / "b3"),
            "--keys",
            "radar=iwr1443,pose=optitrack,stamp=clock_s",
            "--no-progress",
        ],
    )
    assert "does not fit the radar config (C=128 chirps" in line
    # bad --keys and missing config file: one line each
    assert "role 'lidar' is unknown" in one_error_line(
        capsys, ["import-h5", str(src), str(tmp_path / "b4"), "--keys", "lidar=x"]
    )
    assert "cannot read radar config" in one_error_line(
        capsys,
        ["import-h5", str(src), str(tmp_path / "b5"), "--config", str(tmp_path / "none.json")],
    )
    assert not any((tmp_path / n).exists() for n in ("b2", "b3", "b4", "b5"))


def test_frames_are_bit_exact_through_cli_bag(good_bag):
    path, cubes, _ = good_bag
    with RadarBagReader(path) as r:
        for (stamp, iq), cube, want in zip(
            r.iter_frames(complex_=False), cubes, FRAME_STAMPS, strict=True
        ):
            assert stamp == want
            np.testing.assert_array_equal(iq, expected_int16(cube))
