"""Shared helpers of the reliability regression and fuzz tests (not a test module itself).

Small bags with several MCAP chunks, a map of the MCAP summary records, bags with hand-made
(bad) messages, and a CLI runner that checks the one-line error policy.
"""
from __future__ import annotations

import struct
from pathlib import Path

import numpy as np

from radar_repr_ros.bag.writer import RadarBagWriter, typestore
from radar_repr_ros.cli.main import main
from radar_repr_ros.config import RadarConfig

#: 64 x 8 x 256 I/Q frames are 512 KiB; rosbags closes an MCAP chunk after 1 MiB, so a
#: 5-frame bag has 3 chunks: [config, scene, tf, poses, f0, f1], [f2, f3], [f4].
CHUNKED_CFG = RadarConfig(num_chirps=64, num_samples=256)
SMALL_CFG = RadarConfig(num_chirps=8, num_samples=32)
FRAME0_NS = 1_000_000_000
FRAME_STEP_NS = 200_000_000
MAGIC = b"\x89MCAP0\r\n"


def frame_stamps(n: int) -> list[int]:
    return [FRAME0_NS + k * FRAME_STEP_NS for k in range(n)]


def sparse_cubes(config: RadarConfig, n: int, seed: int = 0) -> list[np.ndarray]:
    """int16 I/Q frames (C, V, S, 2), mostly zero (so the bag compresses to a few kB) but with
    random values in every frame, so that any mix-up between frames is visible."""
    rng = np.random.default_rng(seed)
    cubes = []
    for _ in range(n):
        iq = np.zeros(config.cube_shape + (2,), np.int16)
        flat = iq.reshape(-1)
        idx = rng.choice(flat.size, size=64, replace=False)
        flat[idx] = rng.integers(-32768, 32767, size=64, dtype=np.int16)
        cubes.append(iq)
    return cubes


def write_small_bag(path: Path, config: RadarConfig = CHUNKED_CFG, n: int = 5, seed: int = 0) -> list[np.ndarray]:
    """A radar bag with ``n`` frames, a pose before each, a scene and a mount; returns the frames."""
    cubes = sparse_cubes(config, n, seed)
    mount = {"parent": "base_link", "child": "radar_link", "translation": [0.1, 0.0, 0.05],
             "rotation_xyzw": [0.0, 0.0, 0.0, 1.0]}
    with RadarBagWriter(path, config, {"name": "fuzz", "seed": seed}, radar_mount=mount) as w:
        for k, stamp in enumerate(frame_stamps(n)):
            w.write_poses([stamp - 1000], [[0.1 * k, 0.0, 1.0]], [[0.0, 0.0, 0.0, 1.0]])
            w.write_frame(stamp, cubes[k])
    return cubes


def mcap_file(bag: Path) -> Path:
    (path,) = Path(bag).glob("*.mcap")
    return path


def summary_records(data: bytes) -> list[tuple[int, int, int]]:
    """(opcode, offset, record length) of every record of the MCAP summary section (footer last)."""
    summary_start = struct.unpack_from("<Q", data, len(data) - 37 + 9)[0]
    records, pos = [], summary_start
    while pos < len(data) - 8:
        op = data[pos]
        length = struct.unpack_from("<Q", data, pos + 1)[0]
        records.append((op, pos, length))
        if op == 0x02:  # footer
            break
        pos += 9 + length
    return records


def data_records(data: bytes) -> list[tuple[int, int, int]]:
    """(opcode, offset, length) of the records of the data section (header, chunks, indexes...)."""
    summary_start = struct.unpack_from("<Q", data, len(data) - 37 + 9)[0]
    records, pos = [], len(MAGIC)
    while pos < summary_start:
        op = data[pos]
        length = struct.unpack_from("<Q", data, pos + 1)[0]
        records.append((op, pos, length))
        pos += 9 + length
    return records


def rosbags_bag(path: Path, messages) -> None:
    """Write a bag with rosbags directly (no RadarBagWriter checks): ``messages`` is a list of
    ``(topic, msgtype, message)``, logged at 1, 2, 3 ... ns, one connection per topic."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    ts = typestore()
    conns = {}
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        for i, (topic, msgtype, msg) in enumerate(messages):
            if topic not in conns:
                conns[topic] = w.add_connection(topic, msgtype, typestore=ts)
            w.write(conns[topic], i + 1, ts.serialize_cdr(msg, msgtype))


def string_msg(text: str):
    return typestore().types["std_msgs/msg/String"](data=text)


def image_msg(iq: np.ndarray | None = None, **override):
    """A ``sensor_msgs/Image`` carrying int16 I/Q ``iq`` (16SC2), with fields overridden."""
    from radar_repr_ros.codec import adc_image_fields
    types = typestore().types
    header = types["std_msgs/msg/Header"](stamp=types["builtin_interfaces/msg/Time"](sec=1, nanosec=0),
                                         frame_id="radar_link")
    fields = adc_image_fields(iq if iq is not None else np.zeros(SMALL_CFG.cube_shape + (2,), np.int16))
    fields.update(override)
    return types["sensor_msgs/msg/Image"](header=header, **fields)


def run_cli(capsys, *argv) -> tuple[int, str, str]:
    """(exit status, stdout, stderr) of ``radar-repr argv`` run in this process."""
    try:
        rc = main([str(a) for a in argv])
    except SystemExit as exc:  # argparse usage errors
        rc = exc.code
    out, err = capsys.readouterr()
    return rc, out, err


def assert_one_line_error(rc: int, err: str, *words: str) -> str:
    """Exit status 2 and exactly one stderr line ``radar-repr: error: ...`` containing ``words``."""
    lines = [line for line in err.splitlines() if line.strip()]
    errors = [line for line in lines if line.startswith("radar-repr: error: ")]
    others = [line for line in lines if line not in errors and not line.startswith("radar-repr: warning: ")]
    assert rc == 2, (rc, err)
    assert len(errors) == 1 and not others, err
    for word in words:
        assert word in errors[0], (word, errors[0])
    return errors[0]
