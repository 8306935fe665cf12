"""Small radar bags written by :class:`RadarBagWriter`, bad bags, and hand-made messages.

* The 4-frame reference bag (:data:`CFG`, :data:`SCENE`, :data:`MOUNT`, :data:`FRAME_STAMPS`,
  :func:`write_bag`): random frames with values that clip both ways, poses at 20 Hz.
* Chunked bags (:data:`CHUNKED_CFG`, :func:`write_small_bag`): sparse frames in several MCAP
  chunks, for the corruption tests.
* :func:`make_bad_bags`: one bag per reason the reader must refuse.
* :func:`rosbags_bag`, :func:`string_msg`, :func:`image_msg`: bags with hand-made messages,
  written by rosbags directly (none of RadarBagWriter's checks).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from radar_repr_ros.bag import codec
from radar_repr_ros.bag.writer import RadarBagWriter, typestore
from radar_repr_ros.config.radar_config import RadarConfig

# --- the 4-frame reference bag --------------------------------------------------------------

CFG = RadarConfig(num_chirps=8, num_samples=32)
SCENE = {  # the scene schema's planes and points (the reader checks them), one free-form key
    "name": "corridor",
    "seed": 7,
    "planes": [
        {
            "name": "wall_x",
            "kind": "wall",
            "center": [3.0, 0.0, 1.0],
            "normal": [-1.0, 0.0, 0.0],
            "u_axis": [0.0, 1.0, 0.0],
            "half_extent": [2.0, 1.0],
            "material": "plaster",
            "two_sided": False,
        }
    ],
    "points": [
        {"name": "pole", "kind": "pole", "position": [1.0, 2.0, 0.5], "rcs_m2": 0.1},
        {"name": "clutter0", "kind": "clutter", "position": [0.0, 0.0, 0.0], "rcs_m2": 0.0},
    ],
    "nested": {"a": [1, 2, 3], "b": None},
}
MOUNT = {
    "parent": "base_link",
    "child": "radar_link",
    "translation": [0.1, -0.02, 0.05],
    "rotation_xyzw": [0.0, 0.0, 0.38268343, 0.92387953],
}
FRAME_STAMPS = [1_000_000_000 + k * 200_000_000 for k in range(4)]


def make_cubes(n=4, seed=0):
    """``n`` complex128 frames of :data:`CFG`; three values of the first clip to int16."""
    rng = np.random.default_rng(seed)
    shape = CFG.cube_shape
    cubes = []
    for _ in range(n):
        cube = (rng.normal(size=shape) + 1j * rng.normal(size=shape)) * 15000.0
        cube[0, 0, 0] = 40000.0 - 50000.0j  # clips both ways
        cube[0, 0, 1] = 32767.5 + 0.5j  # rint -> 32768 clips; 0.5 -> 0 (ties to even)
        cube[0, 0, 2] = -32768.4 - 32768.6j  # -32768 stays, -32769 clips
        cubes.append(cube.astype(np.complex128))
    return cubes


def expected_int16(cube):
    """The int16 I/Q (..., 2) that the writer stores for a complex ``cube``."""
    iq = np.stack([cube.real, cube.imag], axis=-1)
    return np.clip(np.rint(iq), -32768, 32767).astype(np.int16)


def make_poses(n_frames=4):
    """Poses at 20 Hz, from 0.9 s to the last frame + 0.1 s."""
    stamps = np.arange(
        900_000_000, FRAME_STAMPS[n_frames - 1] + 100_000_001, 50_000_000, dtype=np.int64
    )
    t = (stamps - stamps[0]) / 1e9
    pos = np.stack([np.cos(t), np.sin(t), 0.1 * t + 1.0], axis=1)
    yaw = 0.3 * t
    quat = np.stack([np.zeros_like(t), np.zeros_like(t), np.sin(yaw / 2), np.cos(yaw / 2)], axis=1)
    return stamps, pos, quat


def write_bag(path, cubes=None, poses=None, **kw):
    """The reference bag at ``path`` (frames at :data:`FRAME_STAMPS`, poses interleaved);
    returns ``(cubes, (pose stamps, positions, quaternions), clipped values)``."""
    cubes = make_cubes() if cubes is None else cubes
    stamps, pos, quat = make_poses(len(cubes)) if poses is None else poses
    written = 0
    with RadarBagWriter(
        path, CFG, kw.pop("scene", SCENE), radar_mount=kw.pop("radar_mount", MOUNT), **kw
    ) as w:
        for stamp, cube in zip(FRAME_STAMPS[: len(cubes)], cubes, strict=True):
            upto = int(np.searchsorted(stamps, stamp, side="right"))
            w.write_poses(stamps[written:upto], pos[written:upto], quat[written:upto])
            written = upto
            w.write_frame(stamp, cube)
        w.write_poses(stamps[written:], pos[written:], quat[written:])
        clipped = w.clipped_values
    return cubes, (stamps, pos, quat), clipped


# --- chunked bags -------------------------------------------------------------------------

#: 64 x 8 x 256 I/Q frames are 512 KiB; rosbags closes an MCAP chunk after 1 MiB, so a
#: 5-frame bag has 3 chunks: [config, scene, tf, poses, f0, f1], [f2, f3], [f4].
CHUNKED_CFG = RadarConfig(num_chirps=64, num_samples=256)
SMALL_CFG = RadarConfig(num_chirps=8, num_samples=32)
FRAME0_NS = 1_000_000_000
FRAME_STEP_NS = 200_000_000


def frame_stamps(n: int) -> list[int]:
    """The frame stamps of :func:`write_small_bag`."""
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


def write_small_bag(
    path: Path, config: RadarConfig = CHUNKED_CFG, n: int = 5, seed: int = 0
) -> list[np.ndarray]:
    """A radar bag with ``n`` frames, a pose before each, a scene and a mount; returns the
    frames."""
    cubes = sparse_cubes(config, n, seed)
    mount = {
        "parent": "base_link",
        "child": "radar_link",
        "translation": [0.1, 0.0, 0.05],
        "rotation_xyzw": [0.0, 0.0, 0.0, 1.0],
    }
    with RadarBagWriter(path, config, {"name": "fuzz", "seed": seed}, radar_mount=mount) as w:
        for k, stamp in enumerate(frame_stamps(n)):
            w.write_poses([stamp - 1000], [[0.1 * k, 0.0, 1.0]], [[0.0, 0.0, 0.0, 1.0]])
            w.write_frame(stamp, cubes[k])
    return cubes


# --- hand-made messages and bad bags --------------------------------------------------------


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
    """A ``std_msgs/String``."""
    return typestore().types["std_msgs/msg/String"](data=text)


def image_msg(iq: np.ndarray | None = None, **override):
    """A ``sensor_msgs/Image`` carrying int16 I/Q ``iq`` (16SC2, zeros of :data:`SMALL_CFG` by
    default), with fields overridden."""
    types = typestore().types
    header = types["std_msgs/msg/Header"](
        stamp=types["builtin_interfaces/msg/Time"](sec=1, nanosec=0), frame_id="radar_link"
    )
    fields = codec.adc_image_fields(
        iq if iq is not None else np.zeros(SMALL_CFG.cube_shape + (2,), np.int16)
    )
    fields.update(override)
    return types["sensor_msgs/msg/Image"](header=header, **fields)


def make_bad_bags(root: Path) -> dict[str, Path]:
    """Paths of bags under ``root`` that must each raise BagError (name -> path); the reader's
    message for each is in ``test_bag_io.EXPECTED_MESSAGES``."""
    bags = {}
    bags["missing"] = root / "does_not_exist"
    bags["not_a_bag"] = root / "plain_dir"
    bags["not_a_bag"].mkdir()
    (bags["not_a_bag"] / "notes.txt").write_text("hello")

    good = root / "to_truncate"
    write_bag(good)
    mcap = good / "to_truncate.mcap"
    data = mcap.read_bytes()
    mcap.write_bytes(data[: len(data) // 2])
    bags["truncated"] = good

    wrong = root / "wrong_type"
    rosbags_bag(
        wrong,
        [
            ("/radar/config", "std_msgs/msg/String", string_msg(CFG.to_json())),
            ("/radar/adc", "std_msgs/msg/String", string_msg("not an image")),
        ],
    )
    bags["wrong_type"] = wrong

    no_cfg = root / "no_config"
    img = image_msg(expected_int16(make_cubes(1)[0]))
    rosbags_bag(no_cfg, [("/radar/adc", "sensor_msgs/msg/Image", img)])
    bags["no_config"] = no_cfg
    return bags


def forge_texts(src: Path, dst: Path, texts: dict[str, str]) -> Path:
    """A copy of bag ``src`` at ``dst`` (written by rosbags: every message, type and QoS kept)
    whose ``std_msgs/String`` topics named in ``texts`` carry the given text instead: a bag
    edited after :class:`RadarBagWriter` wrote it.  Returns ``dst``."""
    from rosbags.rosbag2 import Reader, StoragePlugin, Writer

    ts = typestore()
    with Reader(src) as reader, Writer(dst, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        conns = {
            c.id: w.add_connection(
                c.topic, c.msgtype, typestore=ts, offered_qos_profiles=c.ext.offered_qos_profiles
            )
            for c in reader.connections
        }
        for conn, stamp, raw in reader.messages():
            if conn.topic in texts:
                raw = ts.serialize_cdr(string_msg(texts[conn.topic]), "std_msgs/msg/String")
            w.write(conns[conn.id], stamp, raw)
    return dst
