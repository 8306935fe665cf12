"""Every reproduction of issue 9 (bad input must give one ``radar-repr: error: ...`` line and exit
status 2, or a correct result; no frame silently lost; no partial files left behind)."""

from __future__ import annotations

import json
import os
import signal
import struct
import subprocess
import sys
import time
import warnings
from pathlib import Path

import h5py
import numpy as np
import pytest
import yaml
from helpers.bags import (
    SMALL_CFG,
    frame_stamps,
    image_msg,
    rosbags_bag,
    string_msg,
    write_small_bag,
)
from helpers.cli import assert_one_line_error, run_cli
from helpers.mcap import mcap_file, summary_records
from helpers.process import sigint_default

from radar_repr_ros.bag.errors import BagError
from radar_repr_ros.bag.reader import RadarBagReader
from radar_repr_ros.bag.writer import RadarBagWriter
from radar_repr_ros.config import ConfigError, RadarConfig
from radar_repr_ros.dsp import range_azimuth_map, range_doppler_azimuth_maps, range_doppler_map

RADAR_REPR = str(Path(sys.executable).with_name("radar-repr"))  # the installed entry point


@pytest.fixture(scope="module")
def good_bag(tmp_path_factory):
    path = tmp_path_factory.mktemp("good") / "good"
    cubes = write_small_bag(path)
    return path, cubes


def _copy_bag(src: Path, dst: Path) -> Path:
    import shutil

    shutil.copytree(src, dst)
    return dst


# --- 1. configs are validated for types at the boundary -----------------------------------------


@pytest.mark.parametrize(
    "changes, name",
    [
        ({"frame_rate_hz": "5"}, "frame_rate_hz"),
        ({"start_frequency_hz": "7.7e10"}, "start_frequency_hz"),
        ({"noise_figure_db": "15"}, "noise_figure_db"),
        ({"tx_power_dbm": "12"}, "tx_power_dbm"),  # passed validation, crashed in sim/synth.py
        ({"num_chirps": "128"}, "num_chirps"),
        ({"frame_rate_hz": True}, "frame_rate_hz"),
        ({"frame_id": 5}, "frame_id"),
        ({"extra": 5}, "extra"),  # TypeError in to_dict
        ({"extra": {1: 2}}, "extra"),
        ({"num_angle_bins": None}, "num_angle_bins"),
    ],
)
def test_config_types_are_config_errors_naming_the_field(changes, name):
    with pytest.raises(ConfigError, match=name):
        RadarConfig.from_dict(changes)


def test_yaml_config_with_mixed_key_types_is_a_config_error():
    with pytest.raises(ConfigError, match="keys must be strings"):
        RadarConfig.from_yaml("1: 2\na: 3\n")  # TypeError in sorted() before


def test_numbers_are_normalized_so_the_config_serializes():
    cfg = RadarConfig.from_dict(
        {"num_chirps": np.int64(64), "frame_rate_hz": np.float32(5.0), "num_rx": 4.0}
    )
    assert type(cfg.num_chirps) is int and type(cfg.frame_rate_hz) is float and cfg.num_rx == 4
    assert RadarConfig.from_json(cfg.to_json()) == cfg


@pytest.mark.parametrize(
    "text, name",
    [
        ('{"frame_rate_hz": "5"}', "frame_rate_hz"),
        ('{"tx_power_dbm": "12"}', "tx_power_dbm"),
        ('{"extra": 5}', "extra"),
    ],
)
def test_simulate_with_a_badly_typed_config_is_one_line(tmp_path, capsys, text, name):
    cfg = tmp_path / "cfg.json"
    cfg.write_text(text)
    rc, _, err = run_cli(
        capsys,
        "simulate",
        "--scenario",
        "target",
        "--frames",
        "1",
        "--out",
        tmp_path / "b",
        "--config",
        cfg,
        "--quiet",
    )
    assert_one_line_error(rc, err, name)
    assert not (tmp_path / "b").exists()


def test_simulate_with_mixed_key_yaml_config_is_one_line(tmp_path, capsys):
    cfg = tmp_path / "cfg.yaml"
    cfg.write_text("1: 2\na: 3\n")
    rc, _, err = run_cli(
        capsys,
        "simulate",
        "--scenario",
        "target",
        "--frames",
        "1",
        "--out",
        tmp_path / "b",
        "--config",
        cfg,
        "--quiet",
    )
    assert_one_line_error(rc, err, "keys must be strings")


def test_import_h5_with_a_badly_typed_config_is_one_line(tmp_path, capsys):
    cfg = tmp_path / "cfg.json"
    cfg.write_text('{"noise_figure_db": "15"}')
    src = tmp_path / "seq.h5"
    with h5py.File(src, "w") as f:
        f["radar"] = np.zeros((1,) + SMALL_CFG.cube_shape + (2,), np.int16)
    rc, _, err = run_cli(
        capsys, "import-h5", src, tmp_path / "out", "--config", cfg, "--no-progress"
    )
    assert_one_line_error(rc, err, "noise_figure_db")


@pytest.mark.parametrize(
    "cfg_json, name",
    [
        (json.dumps({**SMALL_CFG.to_dict(), "frame_rate_hz": "5"}), "frame_rate_hz"),
        (json.dumps({**SMALL_CFG.to_dict(), "extra": 5}), "extra"),
    ],
)
def test_bag_carrying_a_badly_typed_config(tmp_path, capsys, cfg_json, name):
    bag = tmp_path / "bag"
    rosbags_bag(
        bag,
        [
            ("/radar/config", "std_msgs/msg/String", string_msg(cfg_json)),
            ("/radar/adc", "sensor_msgs/msg/Image", image_msg()),
        ],
    )
    with pytest.raises(BagError, match=name):  # was TypeError
        RadarBagReader(bag)
    rc, _, err = run_cli(capsys, "info", bag)
    assert_one_line_error(rc, err, name, str(bag))
    rc, _, err = run_cli(
        capsys, "evaluate", bag, "--out", tmp_path / "rep", "--quiet", "--methods", "radar"
    )
    assert_one_line_error(rc, err, name)


# --- 2. odd num_chirps: rejected, since the Doppler axis needs an even count -------------------


def test_odd_num_chirps_is_rejected_with_one_sentence():
    with pytest.raises(ConfigError, match="num_chirps must be even"):
        RadarConfig(num_chirps=127)


def test_static_target_lands_on_the_zero_velocity_bin_for_even_counts():
    """Why odd counts are refused: 0 m/s must sit at bin C//2.  A static tone (the same phase on
    every chirp) in range bin 10 must peak at Doppler column C//2, where doppler_bins_mps is 0."""
    cfg = RadarConfig(num_chirps=16, num_samples=64)
    s = np.arange(cfg.num_samples)
    tone = np.exp(2j * np.pi * 10 * s / cfg.num_samples) * 1000.0
    cube = np.broadcast_to(tone, cfg.cube_shape).astype(np.complex64)
    rd = range_doppler_map(cube, cfg)
    k, d = np.unravel_index(np.argmax(rd), rd.shape)
    assert (k, d) == (10, cfg.num_chirps // 2)
    assert cfg.doppler_bins_mps[d] == 0.0


# --- 2. frames silently lost: the reader counts what it decodes ---------------------------------


def _flip_summary_opcode(bag: Path, opcode: int, which: int) -> None:
    path = mcap_file(bag)
    data = bytearray(path.read_bytes())
    offsets = [pos for op, pos, _ in summary_records(bytes(data)) if op == opcode]
    data[offsets[which]] ^= 0x01
    path.write_bytes(bytes(data))


@pytest.mark.parametrize(
    "opcode, which", [(0x04, 2), (0x08, 0), (0x08, 2)]
)  # /radar/adc channel, chunk indexes
def test_flipped_summary_opcode_is_an_error_not_fewer_frames(
    good_bag, tmp_path, capsys, opcode, which
):
    bag = _copy_bag(good_bag[0], tmp_path / "flipped")
    _flip_summary_opcode(bag, opcode, which)
    with pytest.raises(BagError, match="corrupt"):
        with RadarBagReader(bag) as r:
            list(r.iter_frames())
    rc, _, err = run_cli(capsys, "info", bag)
    assert_one_line_error(rc, err, str(bag), "corrupt")
    rc, _, err = run_cli(
        capsys, "evaluate", bag, "--out", tmp_path / "rep", "--quiet", "--methods", "radar"
    )
    assert_one_line_error(rc, err, "corrupt")


def test_chunk_dropping_messages_at_read_time_is_an_error(good_bag, tmp_path, capsys):
    """The indexes agree, but the second chunk's ChunkIndex start time is moved past its first
    frame, so rosbags skips that frame: the read itself must notice it got 4 of 5."""
    bag = _copy_bag(good_bag[0], tmp_path / "late_start")
    path = mcap_file(bag)
    data = bytearray(path.read_bytes())
    chunk_indexes = [pos for op, pos, _ in summary_records(bytes(data)) if op == 0x08]
    pos = chunk_indexes[1] + 9  # message_start_time, then message_end_time
    start, end = struct.unpack_from("<QQ", data, pos)
    assert (start, end) == (frame_stamps(5)[2] - 1000, frame_stamps(5)[3])  # pose 2 ... frame 3
    struct.pack_into("<Q", data, pos, end)
    path.write_bytes(bytes(data))
    with RadarBagReader(bag) as r:  # opens fine: every count agrees
        assert r.frame_count == 5
        with pytest.raises(BagError, match="read 4 of the 5 /radar/adc messages"):
            list(r.iter_frames())
    rc, _, err = run_cli(capsys, "info", bag)
    assert_one_line_error(rc, err, "read 4 of the 5")


def test_edited_message_count_in_metadata_is_an_error(good_bag, tmp_path, capsys):
    bag = _copy_bag(good_bag[0], tmp_path / "edited")
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())
    for topic in meta["rosbag2_bagfile_information"]["topics_with_message_count"]:
        if topic["topic_metadata"]["name"] == "/radar/adc":
            topic["message_count"] = 50
    (bag / "metadata.yaml").write_text(yaml.safe_dump(meta))
    rc, _, err = run_cli(capsys, "info", bag)  # reported 50 before
    assert_one_line_error(rc, err, "50 in metadata.yaml", "5 in the MCAP statistics")


def test_writer_frame_count_in_metadata_is_checked(good_bag, tmp_path):
    bag = _copy_bag(good_bag[0], tmp_path / "frames_edited")
    text = (bag / "metadata.yaml").read_text()
    assert "radar_repr_ros.frames: '5'" in text
    (bag / "metadata.yaml").write_text(
        text.replace("radar_repr_ros.frames: '5'", "radar_repr_ros.frames: '6'")
    )
    with pytest.raises(BagError, match="wrote 6 frames, but 5"):
        RadarBagReader(bag)


def test_good_bag_reads_every_frame_exactly(good_bag, capsys):
    bag, cubes = good_bag
    with RadarBagReader(bag) as r:
        frames = list(r.iter_frames(complex_=False))
    assert [s for s, _ in frames] == frame_stamps(5)
    for (_, got), want in zip(frames, cubes, strict=True):
        np.testing.assert_array_equal(got, want)
    rc, out, err = run_cli(capsys, "info", bag)
    assert rc == 0 and "5 decoded and checked" in out and err == ""


@pytest.mark.parametrize(
    "fn,backend",
    [("rdra", None), ("ra", None)]
    + [(f"RadarDSP.{m}", be) for m in ("maps", "ra") for be in ("numpy", "torch")],
)
def test_huge_finite_input_gives_an_error_not_inf_in_the_ra_map(fn, backend):
    """The module functions (the reference) and RadarDSP (fused, with each FFT backend)."""
    cfg = RadarConfig(num_chirps=16, num_samples=64, num_angle_bins=32)
    rng = np.random.default_rng(0)
    cube = (
        (rng.normal(size=cfg.cube_shape) + 1j * rng.normal(size=cfg.cube_shape)) * 1e36
    ).astype(np.complex64)
    assert np.isfinite(cube).all()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # numpy's overflow notice on the way
        if fn.startswith("RadarDSP"):  # the interface every consumer uses
            from radar_repr_ros.dsp import RadarDSP

            dsp = RadarDSP(cfg, backend=backend)
            with pytest.raises(ValueError, match="non-finite"):
                dsp.maps(cube) if fn.endswith("maps") else dsp.ra(cube)
            return
        with pytest.raises(ValueError, match="non-finite maps"):
            if fn == "rdra":
                range_doppler_azimuth_maps(cube, cfg)
            else:
                range_azimuth_map(cube, cfg)


# --- 3. success on garbage -------------------------------------------------------------------


def test_import_h5_of_zero_length_datasets_is_an_error(tmp_path, capsys):
    src = tmp_path / "seq.h5"
    with h5py.File(src, "w") as f:
        f["radar"] = np.zeros((0,) + SMALL_CFG.cube_shape + (2,), np.int16)
        f["pose"] = np.zeros((0, 7))
        f["timestamp"] = np.zeros(0)
    cfg = tmp_path / "cfg.json"
    cfg.write_text(SMALL_CFG.to_json())
    rc, _, err = run_cli(
        capsys, "import-h5", src, tmp_path / "out", "--config", cfg, "--no-progress"
    )
    assert_one_line_error(rc, err, "0 time steps")
    assert not (tmp_path / "out").exists()


def test_info_on_a_bag_whose_frames_do_not_decode(tmp_path, capsys):
    bag = tmp_path / "undecodable"
    good = np.zeros(SMALL_CFG.cube_shape + (2,), np.int16)
    rosbags_bag(
        bag,
        [
            ("/radar/config", "std_msgs/msg/String", string_msg(SMALL_CFG.to_json())),
            ("/radar/adc", "sensor_msgs/msg/Image", image_msg(good, encoding="mono16")),
            ("/radar/adc", "sensor_msgs/msg/Image", image_msg(good, encoding="mono16")),
        ],
    )
    rc, _, err = run_cli(capsys, "info", bag)  # exit 0 before
    assert_one_line_error(rc, err, "frame 0 does not decode", "encoding 'mono16'")


def test_two_differing_config_messages_are_rejected(tmp_path, capsys):
    bag = tmp_path / "two_configs"
    other = SMALL_CFG.replace(noise_figure_db=10.0)
    rosbags_bag(
        bag,
        [
            ("/radar/config", "std_msgs/msg/String", string_msg(SMALL_CFG.to_json())),
            ("/radar/config", "std_msgs/msg/String", string_msg(other.to_json())),
            ("/radar/adc", "sensor_msgs/msg/Image", image_msg()),
        ],
    )
    rc, _, err = run_cli(capsys, "info", bag)
    assert_one_line_error(rc, err, "2 /radar/config messages that differ")


def test_two_identical_config_messages_are_used_with_a_warning(tmp_path, capsys):
    bag = tmp_path / "same_configs"
    rosbags_bag(
        bag,
        [
            ("/radar/config", "std_msgs/msg/String", string_msg(SMALL_CFG.to_json())),
            ("/radar/config", "std_msgs/msg/String", string_msg(SMALL_CFG.to_json())),
            ("/radar/adc", "sensor_msgs/msg/Image", image_msg()),
        ],
    )
    with pytest.warns(UserWarning, match="2 identical /radar/config"):
        RadarBagReader(bag).close()
    rc, out, err = run_cli(capsys, "info", bag)
    assert rc == 0 and "1 decoded and checked" in out
    assert err.strip() == (
        f"radar-repr: warning: bag {bag} has 2 identical /radar/config messages; using the first"
    )


# --- 1. / 4. simulate: bounds, overwrite inside a bag, SIGTERM, stale partials ----------------


def test_simulate_a_billion_frames_is_refused_up_front(tmp_path, capsys):
    t0 = time.perf_counter()
    rc, _, err = run_cli(
        capsys,
        "simulate",
        "--scenario",
        "aisles",
        "--frames",
        "1000000000",
        "--out",
        tmp_path / "huge",
        "--quiet",
    )
    assert_one_line_error(rc, err, "--frames 1000000000", "at most 1 h (18000 frames)")
    assert (
        time.perf_counter() - t0 < 30
    )  # refused before anything is built (MemoryError after 2 s before)
    assert list(tmp_path.iterdir()) == []


def test_simulate_larger_than_the_free_disk_is_refused(tmp_path, capsys, monkeypatch):
    import shutil
    from collections import namedtuple

    usage = namedtuple("usage", "total used free")
    monkeypatch.setattr(shutil, "disk_usage", lambda path: usage(10**9, 10**9 - 10**6, 10**6))
    rc, _, err = run_cli(
        capsys,
        "simulate",
        "--scenario",
        "target",
        "--frames",
        "100",
        "--out",
        tmp_path / "b",
        "--quiet",
    )
    assert_one_line_error(rc, err, "--frames 100 needs at least", "GB are free")


def test_simulate_overwrite_out_dot_inside_a_bag(good_bag, tmp_path, capsys, monkeypatch):
    bag = _copy_bag(good_bag[0], tmp_path / "inside")
    before = sorted(p.name for p in bag.iterdir())
    monkeypatch.chdir(bag)
    rc, _, err = run_cli(
        capsys,
        "simulate",
        "--scenario",
        "target",
        "--frames",
        "1",
        "--overwrite",
        "--out",
        ".",
        "--quiet",
    )
    assert_one_line_error(rc, err, "current directory")  # rosbags WriterError before
    assert sorted(p.name for p in bag.iterdir()) == before  # no ..XXXX.partial inside the bag
    assert [p.name for p in tmp_path.iterdir()] == ["inside"]


def test_writer_on_a_dotted_path_builds_next_to_the_bag(tmp_path, monkeypatch):
    (tmp_path / "a").mkdir()
    monkeypatch.chdir(tmp_path / "a")
    write_small_bag(Path("../b/."), SMALL_CFG, n=1)  # normalized: the partial is a sibling of b
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a", "b"]
    assert list((tmp_path / "a").iterdir()) == []
    with RadarBagReader(tmp_path / "b") as r:
        assert r.frame_count == 1


def _dead_pid() -> int:
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def test_stale_partials_of_dead_writers_are_removed_with_a_warning(tmp_path):
    target = tmp_path / "bag"
    stale = tmp_path / ".bag.dead1234.partial"
    (stale / "bag").mkdir(parents=True)
    (stale / "bag" / "bag.mcap").write_bytes(b"\x89MCAP0\r\n half")
    (stale / ".owner").write_text(f"{_dead_pid()}\n")
    legacy = tmp_path / ".bag.legacy.partial"  # from before owner files: age alone decides
    legacy.mkdir()
    alive = tmp_path / ".bag.alive.partial"  # a writer still running elsewhere: kept
    alive.mkdir()
    (alive / ".owner").write_text(f"{os.getppid()}\n")
    other = tmp_path / ".other.x.partial"  # another target's: kept
    other.mkdir()
    old = time.time() - 3600
    for p in (stale, legacy, alive, other):
        os.utime(p, (old, old))
    with pytest.warns(UserWarning, match="partial bag left by an interrupted write") as record:
        write_small_bag(target, SMALL_CFG, n=1)
    assert len(record) == 2
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        ".bag.alive.partial",
        ".other.x.partial",
        "bag",
    ]


def _simulate_in_subprocess(tmp_path: Path, *extra: str) -> subprocess.Popen:
    cfg = tmp_path / "cfg.json"
    cfg.write_text(RadarConfig(num_chirps=16, num_samples=64).to_json())
    return subprocess.Popen(
        [
            RADAR_REPR,
            "simulate",
            "--scenario",
            "target",
            "--frames",
            "2000",
            "--out",
            str(tmp_path / "bag"),
            "--config",
            str(cfg),
            "--quiet",
            *extra,
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=sigint_default,
    )


@pytest.mark.parametrize(
    "sig, code, word", [(signal.SIGTERM, 143, "terminated"), (signal.SIGINT, 130, "interrupted")]
)
def test_sigterm_during_simulate_leaves_nothing_behind(tmp_path, sig, code, word):
    proc = _simulate_in_subprocess(tmp_path)
    deadline = time.time() + 120
    while time.time() < deadline and proc.poll() is None:
        partial = [p for p in tmp_path.glob(".bag.*.partial") if list(p.glob("bag/*.mcap"))]
        if partial:
            break
        time.sleep(0.1)
    assert partial, "the writer never started"
    time.sleep(0.5)  # let it write a few frames
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == code, err
    assert err.strip() == f"radar-repr: {word}"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cfg.json"]  # no bag, no partial


# --- 3. import-h5 on odd HDF5 files -------------------------------------------------------------


def _h5(tmp_path, **datasets) -> Path:
    src = tmp_path / "seq.h5"
    with h5py.File(src, "w") as f:
        for name, value in datasets.items():
            f[name] = value
    return src


_RADAR = np.zeros((2,) + SMALL_CFG.cube_shape + (2,), np.int16)
_POSE = np.tile([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0], (2, 1))


@pytest.mark.parametrize(
    "datasets, keys, words",
    [
        ({"radar": h5py.Empty("f4"), "pose": _POSE}, None, ["'radar'", "empty (null) dataspace"]),
        (
            {"radar": h5py.Empty("f4"), "pose": _POSE},
            "radar=radar",
            ["'radar'", "empty (null) dataspace"],
        ),
        (
            {"foo": h5py.Empty("f4"), "pose": _POSE},
            None,
            ["no radar dataset", "foo (empty dataspace)"],
        ),
        (
            {"radar": _RADAR, "pose": np.zeros(2, dtype=[("x", "f8"), ("y", "f8")])},
            None,
            ["'pose'", "compound"],
        ),
        (
            {"radar": _RADAR, "pose": _POSE, "timestamp": np.array([1e12, 1e12 + 0.2])},
            None,
            ["reach 1e+12 s", "beyond ROS time"],
        ),
        (
            {
                "radar": _RADAR,
                "pose": _POSE,
                "timestamp": np.array([2**63 + 5, 2**63 + 9], np.uint64),
            },
            None,
            ["beyond ROS time"],
        ),
    ],
)
def test_import_h5_odd_files_are_one_line(tmp_path, capsys, datasets, keys, words):
    src = _h5(tmp_path, **datasets)
    cfg = tmp_path / "cfg.json"
    cfg.write_text(SMALL_CFG.to_json())
    argv = ["import-h5", src, tmp_path / "out", "--config", cfg, "--no-progress"]
    if keys:
        argv += ["--keys", keys]
    rc, _, err = run_cli(capsys, *argv)
    line = assert_one_line_error(rc, err, *words)
    assert "negative" not in line
    assert not (tmp_path / "out").exists()


# --- 5. messages ---------------------------------------------------------------------------------


def test_negative_seed_names_the_option(tmp_path, capsys):
    rc, _, err = run_cli(
        capsys,
        "simulate",
        "--scenario",
        "target",
        "--seed",
        "-5",
        "--out",
        tmp_path / "b",
        "--quiet",
    )
    assert_one_line_error(rc, err, "--seed")


def test_existing_output_names_the_overwrite_option(good_bag, tmp_path, capsys):
    with pytest.raises(BagError, match="--overwrite"):
        RadarBagWriter(good_bag[0], SMALL_CFG)
    src = _h5(tmp_path, radar=_RADAR, pose=_POSE)
    cfg = tmp_path / "cfg.json"
    cfg.write_text(SMALL_CFG.to_json())
    rc, _, err = run_cli(capsys, "import-h5", src, good_bag[0], "--config", cfg, "--no-progress")
    assert_one_line_error(rc, err, "--overwrite")
    rc, _, err = run_cli(
        capsys, "simulate", "--scenario", "target", "--out", good_bag[0], "--quiet"
    )
    assert_one_line_error(rc, err, "--overwrite")


def test_info_into_a_closed_pipe_exits_quietly(good_bag):
    proc = subprocess.Popen(
        [RADAR_REPR, "info", str(good_bag[0])], stdout=subprocess.PIPE, stderr=subprocess.PIPE
    )
    proc.stdout.close()  # like `| head -1` that has already exited
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=60) == 141
    assert err == ""  # was "radar-repr: error: [Errno 32] Broken pipe"


def test_info_piped_to_head_prints_one_line(good_bag):
    out = subprocess.run(
        f"{RADAR_REPR} info {good_bag[0]} | head -1",
        shell=True,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.stdout.startswith("bag:") and out.stdout.count("\n") == 1
    assert out.stderr == ""


# --- 3. / 5. evaluate on garbage (tasks/evaluate.py is MODELS'; these check the CLI end to end) --


@pytest.fixture(scope="module")
def wall_bag(tmp_path_factory):
    path = tmp_path_factory.mktemp("wall") / "wall"
    assert (
        run_cli_plain(
            "simulate",
            "--scenario",
            "wall",
            "--frames",
            "4",
            "--seed",
            "3",
            "--out",
            path,
            "--quiet",
        )
        == 0
    )
    return path


def run_cli_plain(*argv) -> int:
    from radar_repr_ros.cli.main import main

    return main([str(a) for a in argv])


def _rebuild(src: Path, dst: Path, *, poses=None, swap_frames: bool = False) -> Path:
    """Copy a bag message by message with rosbags (no writer checks): ``poses(stamps, pos, quat)``
    returns replacement poses; ``swap_frames`` swaps the header stamps of frames 1 and 2."""
    from radar_repr_ros.bag.writer import typestore

    types = typestore().types
    with RadarBagReader(src) as r:
        cfg_json, scene_json = r.config.to_json(), json.dumps(r.scene)
        frames = list(r.iter_frames(complex_=False))
        p_ns, p, q = r.read_poses()
    if poses is not None:
        p_ns, p, q = poses(p_ns, p, q)
    stamps = [s for s, _ in frames]
    if swap_frames:
        stamps[1], stamps[2] = stamps[2], stamps[1]

    def header(ns, frame_id):
        return types["std_msgs/msg/Header"](
            stamp=types["builtin_interfaces/msg/Time"](
                sec=int(ns) // 10**9, nanosec=int(ns) % 10**9
            ),
            frame_id=frame_id,
        )

    timeline = [
        (
            int(ns),
            0,
            (
                "/mocap/pose",
                "geometry_msgs/msg/PoseStamped",
                types["geometry_msgs/msg/PoseStamped"](
                    header=header(ns, "mocap"),
                    pose=types["geometry_msgs/msg/Pose"](
                        position=types["geometry_msgs/msg/Point"](*map(float, pos)),
                        orientation=types["geometry_msgs/msg/Quaternion"](*map(float, quat)),
                    ),
                ),
            ),
        )
        for ns, pos, quat in zip(p_ns, p, q, strict=True)
    ]
    for (log_ns, iq), stamp in zip(frames, stamps, strict=True):
        msg = image_msg(iq)
        msg.header.stamp.sec, msg.header.stamp.nanosec = stamp // 10**9, stamp % 10**9
        timeline.append((log_ns, 1, ("/radar/adc", "sensor_msgs/msg/Image", msg)))
    messages = [
        ("/radar/config", "std_msgs/msg/String", string_msg(cfg_json)),
        ("/scene", "std_msgs/msg/String", string_msg(scene_json)),
    ]
    messages += [m for _, _, m in sorted(timeline, key=lambda t: t[:2])]
    rosbags_bag(dst, messages)
    return dst


@pytest.mark.compile
@pytest.mark.parametrize(
    "name, poses, reason",
    [
        ("early", lambda ns, p, q: (ns - (ns[-1] - ns[0]) - 10**10, p, q), "do not overlap"),
        ("nan", lambda ns, p, q: (ns, np.full_like(p, np.nan), q), "finite position"),
        ("zeroq", lambda ns, p, q: (ns, p, np.zeros_like(q)), "non-zero quaternion"),
        ("onestamp", lambda ns, p, q: (np.full_like(ns, ns[0]), p, q), "share one stamp"),
    ],
)
def test_evaluate_with_no_usable_pose_is_one_line_naming_the_bag(
    wall_bag, tmp_path, capsys, name, poses, reason
):
    bag = _rebuild(wall_bag, tmp_path / name, poses=poses)
    rc, _, err = run_cli(
        capsys, "evaluate", bag, "--out", tmp_path / "rep", "--quiet", "--methods", "radar"
    )
    assert_one_line_error(
        rc, err, str(bag), "zero evaluable frames", reason
    )  # exit 0, all '-' before


@pytest.mark.compile
def test_evaluate_stamp_order_error_names_the_bag(wall_bag, tmp_path, capsys):
    bag = _rebuild(wall_bag, tmp_path / "swapped", swap_frames=True)
    rc, _, err = run_cli(
        capsys, "evaluate", bag, "--out", tmp_path / "rep", "--quiet", "--methods", "radar"
    )
    assert_one_line_error(rc, err, str(bag), "stamp")


@pytest.mark.compile
def test_evaluate_results_json_is_strict(wall_bag, tmp_path, capsys):
    bag = _rebuild(wall_bag, tmp_path / "copy")  # the rebuilt bag evaluates like the original
    rc, out, _ = run_cli(
        capsys, "evaluate", bag, "--out", tmp_path / "rep", "--quiet", "--methods", "radar"
    )
    assert rc == 0
    text = (tmp_path / "rep" / "results.json").read_text()

    def no_constants(name):
        raise AssertionError(f"results.json holds the non-JSON constant {name}")

    json.loads(text, parse_constant=no_constants)
    assert "null" in text  # the wall bag has no target tasks: NaN statistics became null


# --- 3. bench sim (SIM's fix, 9d5c2d1) ---------------------------------------------------------


@pytest.mark.parametrize(
    "argv, words",
    [
        (["--frames", "-1"], ["--frames", "-1"]),  # printed -412201 frames/s
        (["--frames", "0"], ["--frames", "got 0"]),  # silently meant 10
        (["--repeats", "0"], ["--repeats"]),
    ],
)
def test_bench_sim_refuses_frame_counts_below_one(capsys, argv, words):
    rc, out, err = run_cli(capsys, "bench", "sim", *argv)
    assert_one_line_error(rc, err, *words)
    assert "frames/s" not in out


def test_pipeline_names_a_bag_whose_pose_stamps_repeat(tmp_path, capsys):
    """Issue 34 row 22: a bag whose MOCAP poses all carry the stamp 2**31 - 1 s stalled the
    graph for 10 s and then blamed "foreign or forged input: evaluator_node/pose_order"; the
    poses come from the bag itself, so the run now refuses the bag up front, naming it."""
    bag = tmp_path / "same_stamp"
    config = SMALL_CFG
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the writer warns about the out-of-order stamps
        with RadarBagWriter(bag, config, {"name": "fuzz", "seed": 0}) as w:
            stamps = frame_stamps(3)
            same = [(2**31 - 1) * 10**9] * 3
            w.write_poses(same, [[0.0, 0.0, 1.0]] * 3, [[0.0, 0.0, 0.0, 1.0]] * 3)
            for k, stamp in enumerate(stamps):
                w.write_frame(stamp, np.zeros(config.cube_shape, np.complex64) + k)
    rc, _out, err = run_cli(capsys, "pipeline", bag, "--model", "none", "--quiet")
    line = assert_one_line_error(rc, err, str(bag), "2 of its 3 MOCAP pose stamps repeat")
    assert "forged" not in line
