"""Bag layer: codec, RadarBagWriter, RadarBagReader, checked with an independent MCAP reader."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest
import yaml
from helpers.bags import (
    CFG,
    FRAME_STAMPS,
    MOUNT,
    SCENE,
    expected_int16,
    make_bad_bags,
    make_cubes,
    write_bag,
)

from radar_repr_ros.bag import codec
from radar_repr_ros.bag.errors import BagError
from radar_repr_ros.bag.reader import RadarBagReader, bag_summary
from radar_repr_ros.bag.writer import RadarBagWriter
from radar_repr_ros.config.radar_config import RadarConfig


@pytest.fixture(scope="module")
def bag(tmp_path_factory):
    path = tmp_path_factory.mktemp("bags") / "good_bag"
    cubes, poses, clipped = write_bag(path)
    return path, cubes, poses, clipped


# --- codec ----------------------------------------------------------------------------------


def test_quantization_rounds_clips_and_counts():
    cube = make_cubes(1)[0]
    iq, n = codec.complex_to_int16_iq(cube, return_clipped=True)
    assert iq.dtype == np.int16 and iq.shape == CFG.cube_shape + (2,)
    np.testing.assert_array_equal(iq, expected_int16(cube))
    raw = np.stack([cube.real, cube.imag], -1)
    assert n == int(np.count_nonzero((np.rint(raw) > 32767) | (np.rint(raw) < -32768)))
    assert n == codec.count_clipped(cube) and n >= 4
    assert tuple(iq[0, 0, 0]) == (32767, -32768)
    assert tuple(iq[0, 0, 1]) == (32767, 0)
    assert tuple(iq[0, 0, 2]) == (-32768, -32768)
    back = codec.int16_iq_to_complex(iq)
    assert back.dtype == np.complex64 and back.shape == CFG.cube_shape
    np.testing.assert_array_equal(back.real, iq[..., 0]) and np.testing.assert_array_equal(
        back.imag, iq[..., 1]
    )
    with pytest.raises(ValueError, match="NaN"):
        codec.complex_to_int16_iq(np.full(CFG.cube_shape, np.nan + 0j))


def test_adc_image_fields_layout_and_zero_copy():
    c, v, s = CFG.cube_shape
    iq = np.arange(c * v * s * 2, dtype=np.int16).reshape(c, v, s, 2)
    f = codec.adc_image_fields(iq)
    assert (f["height"], f["width"], f["encoding"], f["is_bigendian"], f["step"]) == (
        c * v,
        s,
        "16SC2",
        0,
        s * 4,
    )
    assert f["data"].dtype == np.uint8 and f["data"].size == c * v * s * 4
    assert np.shares_memory(f["data"], iq)
    # row r = chirp * V + virtual antenna, interleaved I, Q little-endian
    row = 3 * v + 5
    first = np.frombuffer(f["data"][row * s * 4 : row * s * 4 + 4].tobytes(), "<i2")
    assert tuple(first) == tuple(iq[3, 5, 0])
    back = codec.adc_from_image_fields(
        f["height"], f["width"], f["encoding"], f["step"], f["data"], CFG
    )
    np.testing.assert_array_equal(back, iq)
    assert np.shares_memory(back, iq)
    as_bytes = codec.adc_from_image_fields(c * v, s, "16SC2", s * 4, f["data"].tobytes(), CFG)
    np.testing.assert_array_equal(as_bytes, iq)
    # padded rows are honoured
    padded = np.zeros((c * v, s * 4 + 8), np.uint8)
    padded[:, : s * 4] = f["data"].reshape(c * v, s * 4)
    np.testing.assert_array_equal(
        codec.adc_from_image_fields(c * v, s, "16SC2", s * 4 + 8, padded, CFG), iq
    )


@pytest.mark.parametrize(
    "kw, match",
    [
        (dict(encoding="mono16"), "encoding 'mono16'"),
        (dict(height=10), "radar config needs 64 x 32"),
        (dict(step=64), "step 64 is smaller"),
        (dict(data_len=100), "data has 100 bytes"),
    ],
)
def test_adc_from_image_fields_rejects_mismatch(kw, match):
    c, v, s = CFG.cube_shape
    fields = dict(height=c * v, width=s, encoding="16SC2", step=s * 4)
    data_len = kw.pop("data_len", c * v * s * 4)
    fields.update(kw)
    with pytest.raises(BagError, match=match):
        codec.adc_from_image_fields(
            fields["height"],
            fields["width"],
            fields["encoding"],
            fields["step"],
            np.zeros(data_len, np.uint8),
            CFG,
        )
    with pytest.raises(BagError, match="big-endian"):
        codec.adc_from_image_fields(
            c * v, s, "16SC2", s * 4, np.zeros(c * v * s * 4, np.uint8), CFG, is_bigendian=1
        )


def test_map_helpers_round_trip():
    arr = np.random.default_rng(1).normal(size=(32, 16)).astype(np.float32)
    f = codec.map_image_fields(arr)
    assert (f["height"], f["width"], f["encoding"], f["step"], f["is_bigendian"]) == (
        32,
        16,
        "32FC1",
        64,
        0,
    )
    assert np.shares_memory(f["data"], arr)
    back = codec.map_from_image_fields(
        32, 16, "32FC1", 64, f["data"].tobytes(), expected_shape=(32, 16)
    )
    np.testing.assert_array_equal(back, arr)
    assert back.dtype == np.float32
    f64 = codec.map_image_fields(arr.astype(np.float64))  # converted to float32
    np.testing.assert_array_equal(np.frombuffer(f64["data"].tobytes(), "<f4").reshape(32, 16), arr)
    with pytest.raises(BagError, match="expected 32 x 17"):
        codec.map_from_image_fields(32, 16, "32FC1", 64, f["data"], expected_shape=(32, 17))
    with pytest.raises(BagError, match="encoding"):
        codec.map_from_image_fields(32, 16, "16SC2", 64, f["data"])


def test_stamp_split():
    assert codec.stamp_to_sec_nsec(1_234_567_890_123) == (1234, 567_890_123)
    assert codec.sec_nsec_to_stamp(1234, 567_890_123) == 1_234_567_890_123
    with pytest.raises(ValueError):
        codec.stamp_to_sec_nsec(-1)


# --- independent decode of every topic ------------------------------------------------------


def decode_independently(path):
    """Read the .mcap with the mcap library + mcap_ros2 decoder (not rosbags)."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    mcaps = [p for p in os.listdir(path) if p.endswith(".mcap")]
    assert len(mcaps) == 1
    with open(path / mcaps[0], "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        msgs = [
            (ch.topic, schema.name, m.log_time, dec, ch.metadata)
            for schema, ch, m, dec in reader.iter_decoded_messages(log_time_order=True)
        ]
    return summary, msgs


def test_every_topic_decodes_independently(bag):
    path, cubes, (p_stamps, p_pos, p_quat), clipped = bag
    summary, msgs = decode_independently(path)

    # chunks are zstd-compressed MCAP chunks, and smaller than their content
    assert summary.chunk_indexes
    assert {ci.compression for ci in summary.chunk_indexes} == {"zstd"}
    assert all(ci.compressed_size < ci.uncompressed_size for ci in summary.chunk_indexes)

    by_topic = {}
    for topic, schema, log_time, dec, meta in msgs:
        by_topic.setdefault(topic, []).append((schema, log_time, dec, meta))
    assert set(by_topic) == {"/radar/adc", "/radar/config", "/scene", "/mocap/pose", "/tf_static"}
    assert "/clock" not in by_topic

    # log times are non-decreasing overall
    times = [m[2] for m in msgs]
    assert times == sorted(times)

    # /radar/adc: bytes equal the int16 quantization of what was written
    adc = by_topic["/radar/adc"]
    assert len(adc) == len(cubes)
    c, v, s = CFG.cube_shape
    for (schema, log_time, img, _), cube, stamp in zip(adc, cubes, FRAME_STAMPS, strict=True):
        assert schema == "sensor_msgs/msg/Image"
        assert (img.encoding, img.height, img.width, img.step, img.is_bigendian) == (
            "16SC2",
            c * v,
            s,
            s * 4,
            0,
        )
        assert bytes(img.data) == expected_int16(cube).astype("<i2").tobytes()
        assert img.header.stamp.sec * 10**9 + img.header.stamp.nanosec == stamp == log_time
        assert img.header.frame_id == "radar_link"

    # latched topics: once, at the first stamp written (the first pose, 0.9 s)
    first = int(p_stamps[0])
    ((schema, t_cfg, cfg_msg, _),) = by_topic["/radar/config"]
    assert schema == "std_msgs/msg/String" and t_cfg == first
    assert json.loads(cfg_msg.data) == json.loads(CFG.to_json())
    assert RadarConfig.from_json(cfg_msg.data) == CFG
    ((_, t_scene, scene_msg, _),) = by_topic["/scene"]
    assert t_scene == first and json.loads(scene_msg.data) == SCENE
    ((schema, t_tf, tf_msg, _),) = by_topic["/tf_static"]
    assert schema == "tf2_msgs/msg/TFMessage" and t_tf == first
    (tfs,) = tf_msg.transforms
    assert tfs.header.frame_id == "base_link" and tfs.child_frame_id == "radar_link"
    assert tfs.header.stamp.sec * 10**9 + tfs.header.stamp.nanosec == first
    tr, rot = tfs.transform.translation, tfs.transform.rotation
    assert [tr.x, tr.y, tr.z] == MOUNT["translation"]
    assert [rot.x, rot.y, rot.z, rot.w] == MOUNT["rotation_xyzw"]

    # /mocap/pose
    poses = by_topic["/mocap/pose"]
    assert len(poses) == len(p_stamps)
    for (schema, log_time, msg, _), stamp, p, q in zip(
        poses, p_stamps, p_pos, p_quat, strict=True
    ):
        assert schema == "geometry_msgs/msg/PoseStamped"
        assert msg.header.frame_id == "mocap"
        assert msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec == stamp == log_time
        pp, qq = msg.pose.position, msg.pose.orientation
        assert [pp.x, pp.y, pp.z] == p.tolist() and [qq.x, qq.y, qq.z, qq.w] == q.tolist()

    # QoS in the MCAP channel metadata
    adc_qos = yaml.safe_load(adc[0][3]["offered_qos_profiles"])
    assert adc_qos[0]["reliability"] == "reliable" and adc_qos[0]["durability"] == "volatile"
    cfg_qos = yaml.safe_load(by_topic["/radar/config"][0][3]["offered_qos_profiles"])
    assert cfg_qos[0]["durability"] == "transient_local"


def test_metadata_yaml(bag):
    path, cubes, (p_stamps, _, _), clipped = bag
    meta = yaml.safe_load((path / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["version"] == 9
    assert meta["storage_identifier"] == "mcap"
    assert meta["relative_file_paths"] == ["good_bag.mcap"]
    assert meta["compression_mode"] == "" and meta["compression_format"] == ""  # chunks carry zstd
    counts = {
        t["topic_metadata"]["name"]: t["message_count"] for t in meta["topics_with_message_count"]
    }
    assert counts == {
        "/radar/adc": 4,
        "/radar/config": 1,
        "/scene": 1,
        "/tf_static": 1,
        "/mocap/pose": len(p_stamps),
    }
    assert meta["message_count"] == sum(counts.values())
    assert meta["starting_time"]["nanoseconds_since_epoch"] == int(p_stamps[0])
    assert meta["duration"]["nanoseconds"] == int(p_stamps[-1] - p_stamps[0])
    qos = {
        t["topic_metadata"]["name"]: t["topic_metadata"]["offered_qos_profiles"]
        for t in meta["topics_with_message_count"]
    }
    for topic in ("/radar/config", "/scene", "/tf_static"):
        assert qos[topic][0]["durability"] == "transient_local" and qos[topic][0]["depth"] == 1
    for topic in ("/radar/adc", "/mocap/pose"):
        assert (
            qos[topic][0]["durability"] == "volatile"
            and qos[topic][0]["reliability"] == "reliable"
        )
    types = {
        t["topic_metadata"]["name"]: t["topic_metadata"]["type"]
        for t in meta["topics_with_message_count"]
    }
    assert (
        types["/radar/adc"] == "sensor_msgs/msg/Image"
        and types["/tf_static"] == "tf2_msgs/msg/TFMessage"
    )
    for t in meta["topics_with_message_count"]:
        assert t["topic_metadata"]["type_description_hash"].startswith("RIHS01_")
    assert meta["custom_data"]["radar_repr_ros.clipped_values"] == str(clipped)
    assert clipped == sum(codec.count_clipped(c) for c in cubes)


def test_reader_round_trip(bag):
    path, cubes, (p_stamps, p_pos, p_quat), _ = bag
    with RadarBagReader(path) as r:
        assert r.config == CFG
        assert r.scene == SCENE
        assert r.radar_mount == MOUNT
        assert r.frame_count == 4
        assert r.topics["/radar/adc"] == ("sensor_msgs/msg/Image", 4)
        assert r.topics["/mocap/pose"] == ("geometry_msgs/msg/PoseStamped", len(p_stamps))
        assert r.duration_s == pytest.approx((p_stamps[-1] - p_stamps[0]) / 1e9)
        assert r.chunk_compression() == ["zstd"]
        frames = list(r.iter_frames())
        assert [s for s, _ in frames] == FRAME_STAMPS
        for (_, cube), original in zip(frames, cubes, strict=True):
            assert cube.dtype == np.complex64 and cube.shape == CFG.cube_shape
            q = expected_int16(original)
            np.testing.assert_array_equal(cube.real, q[..., 0])
            np.testing.assert_array_equal(cube.imag, q[..., 1])
        raw = list(r.iter_frames(complex_=False))
        for (_, iq), original in zip(raw, cubes, strict=True):
            assert iq.dtype == np.int16
            np.testing.assert_array_equal(iq, expected_int16(original))
        stamps, pos, quat = r.read_poses()
        assert (
            stamps.dtype == np.int64
            and pos.shape == (len(p_stamps), 3)
            and quat.shape == (len(p_stamps), 4)
        )
        np.testing.assert_array_equal(stamps, p_stamps)
        np.testing.assert_array_equal(pos, p_pos)
        np.testing.assert_array_equal(quat, p_quat)
        topics = [t for t, _, _, _ in r.iter_raw()]
        assert (
            topics[:3] == ["/radar/config", "/scene", "/tf_static"]
            and len(topics) == r.message_count
        )
    s = bag_summary(path)
    assert s["frame_count"] == 4 and s["frame_rate_hz"] == pytest.approx(5.0)
    assert (
        s["scene"]["name"] == "corridor"
        and s["scene"]["num_planes"] == 1
        and s["scene"]["num_points"] == 2
    )
    assert s["chunk_compression"] == ["zstd"]


def test_int16_input_and_single_pose(tmp_path):
    iq = expected_int16(make_cubes(1)[0])
    with RadarBagWriter(tmp_path / "b", CFG) as w:
        w.write_pose(5, [1.0, 2.0, 3.0], [0.0, 0.0, 0.0, 1.0])
        assert w.write_frame(10, iq) == 0
    with RadarBagReader(tmp_path / "b") as r:
        assert r.scene is None and r.radar_mount is None
        ((stamp, back),) = list(r.iter_frames(complex_=False))
        assert stamp == 10
        np.testing.assert_array_equal(back, iq)
        s, p, q = r.read_poses()
        assert (
            s.tolist() == [5] and p.tolist() == [[1.0, 2.0, 3.0]] and q.tolist() == [[0, 0, 0, 1]]
        )


def test_writer_rejects_bad_frames(tmp_path):
    with RadarBagWriter(tmp_path / "b", CFG) as w:
        with pytest.raises(BagError, match="shape"):
            w.write_frame(0, np.zeros((8, 8, 31), np.complex64))
        with pytest.raises(BagError, match="dtype float64"):
            w.write_frame(0, np.zeros(CFG.cube_shape + (2,)))
        with pytest.raises(BagError, match="poses need"):
            w.write_poses([0, 1], np.zeros((2, 3)), np.zeros((3, 4)))


def test_full_size_frame_is_one_mib(tmp_path):
    cfg = RadarConfig()
    rng = np.random.default_rng(3)
    cube = (rng.normal(size=cfg.cube_shape) + 1j * rng.normal(size=cfg.cube_shape)).astype(
        np.complex64
    ) * 50
    f = codec.adc_image_fields(codec.complex_to_int16_iq(cube))
    assert f["data"].size == 2**20 and (f["height"], f["width"]) == (1024, 256)


# --- atomicity ------------------------------------------------------------------------------


def test_exception_leaves_no_bag(tmp_path):
    target = tmp_path / "out"
    with pytest.raises(RuntimeError, match="boom"):
        with RadarBagWriter(target, CFG, SCENE) as w:
            w.write_frame(0, make_cubes(1)[0])
            raise RuntimeError("boom")
    assert not target.exists()
    assert os.listdir(tmp_path) == []  # temporary sibling removed too


def test_output_exists_and_overwrite(tmp_path, bag):
    target = tmp_path / "out"
    write_bag(target)
    with pytest.raises(BagError, match="output path .*out exists"):
        RadarBagWriter(target, CFG)
    # overwrite replaces the bag atomically (one frame now)
    with RadarBagWriter(target, CFG, overwrite=True) as w:
        w.write_frame(0, make_cubes(1)[0])
    with RadarBagReader(target) as r:
        assert r.frame_count == 1 and r.scene is None
    assert sorted(os.listdir(tmp_path)) == ["out"]
    # but never replaces something that is not a bag
    other = tmp_path / "not_a_bag"
    other.mkdir()
    (other / "precious.txt").write_text("keep")
    with pytest.raises(BagError, match="not a rosbag2 bag"):
        RadarBagWriter(other, CFG, overwrite=True)
    assert (other / "precious.txt").read_text() == "keep"


# --- bad inputs -----------------------------------------------------------------------------


EXPECTED_MESSAGES = {
    "missing": "does not exist",
    "not_a_bag": "is not a rosbag2 bag",
    "truncated": "truncated or corrupt",
    "wrong_type": "topic /radar/adc has type std_msgs/msg/String, expected sensor_msgs/msg/Image",
    "no_config": "has no /radar/config message",
}


@pytest.fixture(scope="module")
def bad_bags(tmp_path_factory):
    return make_bad_bags(tmp_path_factory.mktemp("bad"))


@pytest.mark.parametrize("name", sorted(EXPECTED_MESSAGES))
def test_bad_bags_raise_bag_error(bad_bags, name):
    with pytest.raises(BagError, match=EXPECTED_MESSAGES[name]) as info:
        with RadarBagReader(bad_bags[name]) as r:
            list(r.iter_frames())
    assert "\n" not in str(info.value)


def test_corrupt_chunk_raises_bag_error(tmp_path):
    path = tmp_path / "corrupt"
    write_bag(path)
    mcap = path / "corrupt.mcap"
    data = bytearray(mcap.read_bytes())
    mid = len(data) // 2
    data[mid : mid + 64] = bytes(
        64
    )  # zero a stretch inside the compressed chunk, length unchanged
    mcap.write_bytes(bytes(data))
    with pytest.raises(BagError, match="corrupt"):
        with RadarBagReader(path) as r:
            list(r.iter_frames())


def test_out_of_order_warns_and_reader_sorts(tmp_path):
    with pytest.warns(UserWarning, match="out of order"):
        with RadarBagWriter(tmp_path / "b", CFG) as w:
            w.write_frame(1_000, make_cubes(1)[0])
            w.write_pose(500, [0.0, 0.0, 1.0], [0.0, 0.0, 0.0, 1.0])
    with RadarBagReader(tmp_path / "b" / "b.mcap") as r:  # a bare .mcap file is accepted too
        assert [t for _, _, t, _ in r.iter_raw()] == [500, 1_000, 1_000]
        assert r.read_poses()[0].tolist() == [500]


def test_empty_bag_and_mount_validation(tmp_path):
    with RadarBagWriter(tmp_path / "empty", CFG):
        pass
    with RadarBagReader(tmp_path / "empty") as r:
        assert r.config == CFG and r.frame_count == 0 and list(r.iter_frames()) == []
        assert r.read_poses()[1].shape == (0, 3)
    with pytest.raises(BagError, match="radar_mount lacks rotation_xyzw"):
        RadarBagWriter(tmp_path / "m", CFG, radar_mount={"translation": [0, 0, 0]})
    # the mount may also come from the scene dict
    scene = dict(SCENE, radar_mount=MOUNT)
    with RadarBagWriter(tmp_path / "s", CFG, scene) as w:
        w.write_frame(0, make_cubes(1)[0])
    with RadarBagReader(tmp_path / "s") as r:
        assert r.topics["/tf_static"] == ("tf2_msgs/msg/TFMessage", 1) and r.radar_mount == MOUNT


def test_to_byte_array_for_rclpy():
    iq = expected_int16(make_cubes(1)[0])
    f = codec.adc_image_fields(iq)
    arr = codec.to_byte_array(f["data"])
    assert arr.typecode == "B" and arr.tobytes() == iq.astype("<i2").tobytes()
    c, v, s = CFG.cube_shape
    np.testing.assert_array_equal(
        codec.adc_from_image_fields(c * v, s, "16SC2", s * 4, arr, CFG), iq
    )
