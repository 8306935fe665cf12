"""import-h5 core: HDF5 files in the dommel FilePool layout -> radar bag -> RadarBagReader."""

from __future__ import annotations

import numpy as np
import pytest
from helpers.h5 import CFG, T, quantized, sequence_data, write_h5

from radar_repr_ros.bag.errors import BagError
from radar_repr_ros.bag.h5_import import (
    import_h5,
    parse_keys,
    parse_poses,
    radar_layout,
    rotation_matrix_to_quat_xyzw,
    select_sequence,
)
from radar_repr_ros.bag.reader import RadarBagReader


def check_bag(bag, radar, stamps_ns, pose_stamps_ns=None, pose=None):
    with RadarBagReader(bag) as r:
        assert r.config == CFG
        frames = list(r.iter_frames(complex_=False))
        assert [s for s, _ in frames] == list(stamps_ns)
        for (_, iq), cube in zip(frames, radar, strict=True):
            np.testing.assert_array_equal(iq, quantized(cube))
        s, p, q = r.read_poses()
        if pose is not None:
            np.testing.assert_array_equal(s, pose_stamps_ns)
            np.testing.assert_array_equal(p, pose[:, :3])
            np.testing.assert_array_equal(q, pose[:, 3:7])
        return r.scene


def test_default_keys_round_trip(tmp_path):
    radar, pose, t = sequence_data()
    src = tmp_path / "pool"
    src.mkdir()
    write_h5(
        src / "1.h5",
        {"radar": radar, "pose": pose, "timestamp": t, "fps": np.float64(5.0)},
        attrs={"room": "lab"},
    )
    result = import_h5(src, tmp_path / "bag", config=CFG, progress=False)
    assert result["frames"] == T and result["poses"] == T and result["clipped_values"] == 1
    assert result["keys"] == {
        "radar": "radar",
        "pose": "pose",
        "stamp": "timestamp",
        "pose_stamp": None,
    }
    assert result["warnings"] == []
    stamps_ns = np.rint(t * 1e9).astype(np.int64)
    scene = check_bag(tmp_path / "bag", radar, stamps_ns, stamps_ns, pose)
    assert scene["name"] == "1" and scene["source_file"] == "1.h5"
    assert scene["h5_scalars"] == {"fps": 5.0} and scene["h5_attrs"] == {"room": "lab"}


def test_iq_int16_rows_layout_custom_keys_and_pose_stamps(tmp_path):
    radar, pose, _ = sequence_data(1)
    iq = quantized(radar)  # (T, C, V, S, 2) int16
    c, v, s = CFG.cube_shape
    rows = iq.reshape(T, c * v, s, 2)
    stamps_ns = np.array([10, 20, 30, 40], dtype=np.int64) * 10**8
    pose_ns = np.array([5, 15, 25, 35, 45, 55], dtype=np.int64) * 10**8
    pose6 = np.vstack([pose, pose[:2]])
    pose6_wxyz = pose6[:, [0, 1, 2, 6, 3, 4, 5]]
    write_h5(
        tmp_path / "seq.h5",
        {"adc_rows": rows, "mocap_wxyz": pose6_wxyz, "t_ns": stamps_ns, "t_pose": pose_ns},
    )
    keys = parse_keys("radar=adc_rows,pose=mocap_wxyz,stamp=t_ns,pose_stamp=t_pose")
    result = import_h5(
        tmp_path / "seq.h5",
        tmp_path / "bag",
        keys=keys,
        config=CFG,
        progress=False,
        pose_layout="wxyz",
    )
    assert result["layout"] == "iq_rows" and result["frames"] == T and result["poses"] == 6
    check_bag(tmp_path / "bag", radar, stamps_ns, pose_ns, pose6)
    # the bag is written in time order: poses interleaved with the frames
    with RadarBagReader(tmp_path / "bag") as r:
        times = [t for _, _, t, _ in r.iter_raw(["/radar/adc", "/mocap/pose"])]
        assert times == sorted(times)


def test_txrx_layout_homogeneous_poses_and_synthesized_stamps(tmp_path):
    radar, pose, _ = sequence_data(2)
    txrx = radar.reshape(T, CFG.num_chirps, CFG.num_tx, CFG.num_rx, CFG.num_samples)
    yaw = np.arctan2(pose[:, 5], pose[:, 6]) * 2
    mats = np.tile(np.eye(4), (T, 1, 1))
    mats[:, 0, 0], mats[:, 0, 1], mats[:, 1, 0], mats[:, 1, 1] = (
        np.cos(yaw),
        -np.sin(yaw),
        np.sin(yaw),
        np.cos(yaw),
    )
    mats[:, :3, 3] = pose[:, :3]
    mats[2, 0, 0] = np.nan  # a MOCAP drop-out: skipped
    write_h5(tmp_path / "a.h5", {"mmwave": txrx, "mocap": mats})
    write_h5(tmp_path / "b.h5", {"mmwave": txrx, "mocap": mats})
    with pytest.raises(BagError, match="holds 2 sequences .a, b.; choose one with --sequence"):
        import_h5(tmp_path, tmp_path / "bag", config=CFG, progress=False)
    result = import_h5(tmp_path, tmp_path / "bag", config=CFG, sequence="b", progress=False)
    assert (
        result["layout"] == "complex_txrx"
        and result["poses"] == T - 1
        and result["poses_skipped"] == 1
    )
    assert any("stamps synthesized at 5 Hz" in w for w in result["warnings"])
    stamps_ns = np.arange(T, dtype=np.int64) * 200_000_000
    keep = np.array([True, True, False, True])
    with RadarBagReader(tmp_path / "bag") as r:
        assert [s for s, _ in r.iter_frames()] == stamps_ns.tolist()
        for (_, cube), original in zip(r.iter_frames(), radar, strict=True):
            np.testing.assert_array_equal(
                cube, quantized(original)[..., 0] + 1j * quantized(original)[..., 1]
            )
        s, p, q = r.read_poses()
    np.testing.assert_array_equal(s, stamps_ns[keep])
    np.testing.assert_allclose(p, pose[keep, :3])
    np.testing.assert_allclose(q, pose[keep, 3:], atol=1e-12)
    assert r.scene["name"] == "b"


def test_float_iq_scale_and_no_pose(tmp_path):
    radar, _, t = sequence_data(3)
    iq = np.stack([radar.real, radar.imag], -1).astype(np.float32) / 32768.0  # normalized
    write_h5(tmp_path / "n.h5", {"radar": iq, "timestamp": t})
    result = import_h5(
        tmp_path / "n.h5",
        tmp_path / "bag",
        keys={"pose": ""},
        config=CFG,
        progress=False,
        scale=32768.0,
    )
    assert result["poses"] == 0 and result["warnings"] == []
    check_bag(tmp_path / "bag", radar, np.rint(t * 1e9).astype(np.int64))
    result = import_h5(
        tmp_path / "n.h5", tmp_path / "bag2", keys={"pose": ""}, config=CFG, progress=False
    )
    assert any("look normalized" in w for w in result["warnings"])


def test_missing_key_lists_available(tmp_path):
    radar, pose, t = sequence_data()
    write_h5(tmp_path / "s.h5", {"lidar": pose, "imu": t})
    with pytest.raises(BagError) as info:
        import_h5(tmp_path / "s.h5", tmp_path / "bag", config=CFG, progress=False)
    msg = str(info.value)
    assert (
        "no radar dataset found" in msg
        and "available: imu (4,) float64, lidar (4, 7) float64" in msg
    )
    assert "\n" not in msg
    write_h5(tmp_path / "r.h5", {"radar": radar, "timestamp": t})
    with pytest.raises(BagError, match="no dataset 'nope' for pose; available: radar"):
        import_h5(
            tmp_path / "r.h5", tmp_path / "bag", keys={"pose": "nope"}, config=CFG, progress=False
        )
    with pytest.raises(
        BagError, match="no pose dataset found .*pass --keys pose=NAME, or pose= for none"
    ):
        import_h5(tmp_path / "r.h5", tmp_path / "bag", config=CFG, progress=False)
    assert not (tmp_path / "bag").exists()


def test_wrong_shapes(tmp_path):
    radar, pose, t = sequence_data()
    write_h5(tmp_path / "w.h5", {"radar": radar[:, :, :, :16], "pose": pose, "timestamp": t})
    with pytest.raises(
        BagError, match=r"shape \(4, 8, 8, 16\) complex64, which does not fit the radar config"
    ):
        import_h5(tmp_path / "w.h5", tmp_path / "bag", config=CFG, progress=False)
    write_h5(tmp_path / "p.h5", {"radar": radar, "pose": pose[:, :5], "timestamp": t})
    with pytest.raises(BagError, match=r"pose dataset 'pose' has shape \(4, 5\)"):
        import_h5(tmp_path / "p.h5", tmp_path / "bag", config=CFG, progress=False)
    write_h5(tmp_path / "l.h5", {"radar": radar, "pose": pose[:3], "timestamp": t})
    with pytest.raises(BagError, match="pose 'pose' has 3 time steps but radar 'radar' has 4"):
        import_h5(tmp_path / "l.h5", tmp_path / "bag", config=CFG, progress=False)
    write_h5(tmp_path / "t.h5", {"radar": radar, "pose": pose, "timestamp": t[::-1]})
    with pytest.raises(BagError, match="strictly increasing"):
        import_h5(tmp_path / "t.h5", tmp_path / "bag", config=CFG, progress=False)
    assert not (tmp_path / "bag").exists()


def test_existing_output_fails_before_reading(tmp_path):
    (tmp_path / "bag").mkdir()
    with pytest.raises(BagError, match="output path .*bag exists"):
        import_h5(_tiny(tmp_path), tmp_path / "bag", config=CFG, progress=False)
    (tmp_path / "garbage.h5").write_bytes(
        b"not hdf5"
    )  # never opened: the output check comes first
    with pytest.raises(BagError, match="output path .*bag exists"):
        import_h5(tmp_path / "garbage.h5", tmp_path / "bag", config=CFG, progress=False)
    assert list((tmp_path / "bag").iterdir()) == []


def _tiny(tmp_path):
    radar, pose, t = sequence_data()
    write_h5(tmp_path / "tiny.h5", {"radar": radar, "pose": pose, "timestamp": t})
    return tmp_path / "tiny.h5"


def test_helpers():
    assert parse_keys("radar=a, pose=,stamp=t") == {"radar": "a", "pose": "", "stamp": "t"}
    with pytest.raises(BagError, match="role 'lidar' is unknown"):
        parse_keys("lidar=x")
    with pytest.raises(BagError, match="not ROLE=NAME"):
        parse_keys("radar")
    assert radar_layout((3,) + CFG.cube_shape, np.dtype(np.complex64), CFG) == "complex"
    assert radar_layout((3,) + CFG.cube_shape + (2,), np.dtype(np.int16), CFG) == "iq"
    with pytest.raises(BagError, match="does not fit"):
        radar_layout((3,) + CFG.cube_shape, np.dtype(np.int16), CFG)  # real-only samples
    # rotation matrices -> quaternions, including the w ~ 0 branch
    rng = np.random.default_rng(0)
    q = rng.normal(size=(50, 4))
    q[0] = [1, 0, 0, 0]  # 180 deg about x
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q[q[:, 3] < 0] *= -1
    x, y, z, w = q.T
    rot = np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
            np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
            np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
        ],
        1,
    )
    np.testing.assert_allclose(rotation_matrix_to_quat_xyzw(rot), q, atol=1e-12)
    pos, quat = parse_poses(np.ones((2, 3)), "xyzw", "f", "k")
    assert quat.tolist() == [[0, 0, 0, 1]] * 2


def test_select_sequence_errors(tmp_path):
    with pytest.raises(BagError, match="does not exist"):
        select_sequence(tmp_path / "nope")
    with pytest.raises(BagError, match="holds no .h5 files"):
        select_sequence(tmp_path)
    (tmp_path / "x.h5").write_bytes(b"not hdf5")
    with pytest.raises(BagError, match="sequence 'y' not found .*available: x"):
        select_sequence(tmp_path, "y")
    with pytest.raises(BagError, match="not a readable HDF5 file"):
        import_h5(tmp_path, tmp_path / "bag", config=CFG, progress=False)
