"""TI mmWave SDK ``.cfg`` <-> RadarConfig (radar_repr_ros.config.ti_cfg, `radar-repr config`).

Unit conversions are checked against values worked out by hand; every refusal is one line that
names the line, the command and the field.  Pure Python: no ROS, no DSP."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from helpers.cli import assert_one_line_error, run_cli

from radar_repr_ros.config import MAP_FIELDS, RadarConfig
from radar_repr_ros.config.ti_cfg import (
    TiCfgError,
    parse_ti_cfg,
    radar_config_from_ti_cfg,
    read_ti_cfg,
    ti_cfg_from_radar_config,
)

ROOT = Path(__file__).resolve().parents[1]
TABLE1 = ROOT / "configs" / "iwr1443_table1.cfg"

# A demo-style xwr14xx file (SDK 1.x syntax: adcbufCfg without subFrameIdx), with comments, a
# blank line, CRLF endings and processing commands the package keeps but does not interpret.
DEMO_LINES = [
    "% xwr14xx demo-style profile",  # 1
    "sensorStop",  # 2
    "flushCfg",  # 3
    "dfeDataOutputMode 1",  # 4
    "channelCfg 15 5 0",  # 5
    "adcCfg 2 1",  # 6
    "adcbufCfg 0 1 0 1",  # 7
    "profileCfg 0 77 7 6 57 0 0 70 1 256 5209 0 0 30   % fast chirps",  # 8
    "chirpCfg 0 0 0 0 0 0 0 1",  # 9
    "chirpCfg 1 1 0 0 0 0 0 4",  # 10
    "frameCfg 0 1 128 0 200 1 0",  # 11
    "",  # 12
    "lowPower 0 1",  # 13
    "guiMonitor 1 0 0 0 0 0",  # 14
    "clutterRemoval 0",  # 15
    "sensorStart",  # 16
]


def demo(**replace: str) -> str:
    """DEMO_LINES with some lines replaced (key: 'l<number>'), CRLF-terminated."""
    lines = list(DEMO_LINES)
    for key, text in replace.items():
        lines[int(key[1:]) - 1] = text
    return "\r\n".join(lines) + "\r\n"


# --- the shipped Table I file ------------------------------------------------------------------
def test_table1_cfg_imports_as_the_default_config_on_every_map_field():
    got = read_ti_cfg(TABLE1).config
    want = RadarConfig()
    for name in (*MAP_FIELDS, "frame_rate_hz", "if_highpass_hz"):
        # exact: decimal conversions (40 us is 40e-6 s; 40 * 1e-6 is 4.0000000000000003e-05)
        assert getattr(got, name) == getattr(want, name), name
    assert got == want  # every field, extra aside (compare=False)
    # the paper's Table I, by hand
    assert (got.num_chirps, got.num_tx, got.num_rx, got.num_samples) == (128, 2, 4, 256)
    assert got.start_frequency_hz == 77e9 and got.slope_hz_per_s == 50e12
    assert got.sample_rate_hz == 6.24e6 and got.frame_rate_hz == 5.0
    assert (got.adc_start_time_s, got.ramp_end_time_s, got.idle_time_s) == (11e-6, 68e-6, 40e-6)


def test_export_of_the_default_config_is_the_shipped_file_byte_for_byte():
    assert ti_cfg_from_radar_config(RadarConfig()) == TABLE1.read_text(encoding="utf-8")


def test_table1_file_sets_tdm_tx0_tx2_and_a_raw_adc_stream():
    parsed = read_ti_cfg(TABLE1)
    assert parsed.tx_order == (0, 2) and parsed.rx_channels == (0, 1, 2, 3)
    text = TABLE1.read_text()
    assert "channelCfg 15 5 0" in text and "adcCfg 2 1" in text
    assert "frameCfg 0 1 128 0 200 1 0" in text
    assert "profileCfg 0 77 40 11 68 0 0 50 1 256 6240 0 0 30" in text
    s = parsed.stream
    assert (s.lanes, s.adc_bits, s.lvds_enabled, s.lvds_header, s.lvds_data_format) == (
        4,
        16,
        True,
        False,
        "ADC",
    )
    lines = [x for x in text.splitlines() if not x.startswith("%")]
    assert lines[0] == "sensorStop" and lines[-1] == "sensorStart"


# --- unit conversions, by hand -------------------------------------------------------------------
def test_demo_cfg_units_worked_out_by_hand():
    parsed = parse_ti_cfg(demo(), source="demo.cfg")
    c = parsed.config
    assert c.start_frequency_hz == 77e9  # 77 GHz
    assert c.idle_time_s == 7e-6  # 7 us
    assert c.adc_start_time_s == 6e-6  # 6 us
    assert c.ramp_end_time_s == 57e-6  # 57 us
    assert c.slope_hz_per_s == 70e12  # 70 MHz/us = 70e6 Hz / 1e-6 s
    assert c.sample_rate_hz == 5.209e6  # 5209 ksps
    assert c.num_samples == 256 and c.num_chirps == 128  # frameCfg numLoops: chirps per TX
    assert (c.num_tx, c.num_rx) == (2, 4)  # chirps 0..1 on TX0, TX2; rxChannelEn 0b1111
    assert c.frame_rate_hz == 5.0  # 1000 / 200 ms
    assert c.if_highpass_hz == 175e3  # hpfCornerFreq1 0
    # derived: 256 / 5.209 Msps = 49.146 us sampled, 3.440 GHz swept, 4.357 cm bins
    assert c.sampling_time_s == pytest.approx(49.146e-6, rel=1e-4)
    assert c.range_resolution_m == pytest.approx(299792458 / (2 * 70e12 * 256 / 5.209e6))
    assert c.range_resolution_m == pytest.approx(0.04357, abs=1e-5)
    assert c.chirp_period_s == pytest.approx(64e-6)  # idle 7 + ramp end 57 us


def test_fractional_values_convert_exactly():
    text = demo(
        l8="profileCfg 0 77.5 39 7.34 57.14 0 0 29.982 1 240 4884 1 0 30",
        l11="frameCfg 0 1 16 0 33.333 1 0",
    )
    c = radar_config_from_ti_cfg(text)
    assert c.start_frequency_hz == 77.5e9
    assert c.adc_start_time_s == 7.34e-6 and c.ramp_end_time_s == 57.14e-6
    assert c.slope_hz_per_s == 29.982e12
    assert c.sample_rate_hz == 4.884e6 and c.num_samples == 240 and c.num_chirps == 16
    assert c.if_highpass_hz == 235e3  # hpfCornerFreq1 1
    assert c.frame_rate_hz == pytest.approx(1000 / 33.333)  # 30.0003 Hz


def test_unmapped_values_and_raw_lines_go_to_extra():
    parsed = parse_ti_cfg(demo())
    ti = parsed.config.extra["ti_cfg"]
    assert ti["commands"][0] == "sensorStop" and "guiMonitor 1 0 0 0 0 0" in ti["commands"]
    assert "profileCfg 0 77 7 6 57 0 0 70 1 256 5209 0 0 30" in ti["commands"]  # no comment
    assert ti["unmapped"]["rxGain"] == 30 and ti["unmapped"]["lowPowerAdcMode"] == 1
    assert ti["unmapped"]["numFrames"] == 0 and ti["unmapped"]["txStartTime_us"] == 1.0
    assert ti["tx_order"] == [0, 2]
    # adcbufCfg (SDK 1.x: no subFrameIdx): complex, SampleSwap 1, interleaved
    assert (parsed.stream.iq_swap, parsed.stream.channel_interleave) == (1, 0)
    assert parsed.stream.lvds_enabled is None  # the file sets no LVDS session
    json.dumps(parsed.config.to_dict())  # the extra is JSON


def test_a_demo_with_an_lvds_session_for_xwr18xx():
    text = (
        "sensorStop\nflushCfg\ndfeDataOutputMode 1\nchannelCfg 15 5 0\nadcCfg 2 1\n"
        "adcbufCfg -1 0 1 1 1\nprofileCfg 0 77 18 7 57.14 0 0 70 1 256 5209 0 0 30\n"
        "chirpCfg 0 0 0 0 0 0 0 1\nchirpCfg 1 1 0 0 0 0 0 4\nframeCfg 0 1 16 0 100 1 0\n"
        "lowPower 0 0\ncfarCfg -1 0 2 8 4 3 0 15 1\nlvdsStreamCfg -1 1 1 0\nsensorStart\n"
    )
    parsed = parse_ti_cfg(text, device="xwr18xx")
    s = parsed.stream
    assert (s.lanes, s.lvds_enabled, s.lvds_header, s.lvds_data_format) == (2, True, True, "ADC")
    assert (s.iq_swap, s.channel_interleave) == (1, 1)
    assert parsed.config.frame_rate_hz == 10.0
    # the xwr18xx export is the SDK 3.x demo's sequence (adcbufCfg, lvdsStreamCfg)
    fresh = ti_cfg_from_radar_config(RadarConfig(), device="xwr18xx")
    assert "adcbufCfg -1 0 1 1 1" in fresh and "lvdsStreamCfg -1 0 1 0" in fresh
    assert "testFmkCfg" not in fresh


# --- round trips -------------------------------------------------------------------------------
def test_import_export_import_round_trips():
    first = parse_ti_cfg(demo()).config
    text = ti_cfg_from_radar_config(first)
    # the imported command sequence comes back, comments and blank lines dropped
    assert text.splitlines() == first.extra["ti_cfg"]["commands"]
    again = radar_config_from_ti_cfg(text)
    assert again == first and again.extra == first.extra
    assert ti_cfg_from_radar_config(again) == text
    # through JSON as well (what `config import-ti` prints)
    assert RadarConfig.from_json(first.to_json()) == first
    assert ti_cfg_from_radar_config(RadarConfig.from_json(first.to_json())) == text


def test_a_changed_field_rerenders_only_its_command():
    first = parse_ti_cfg(demo()).config
    text = ti_cfg_from_radar_config(first.replace(num_chirps=64, frame_rate_hz=10.0))
    lines = text.splitlines()
    assert "frameCfg 0 1 64 0 100 1 0" in lines
    old = first.extra["ti_cfg"]["commands"]
    assert [x for x in lines if not x.startswith("frameCfg")] == [
        x for x in old if not x.startswith("frameCfg")
    ]
    assert radar_config_from_ti_cfg(text).num_chirps == 64


def test_fresh_configs_round_trip():
    for config in (
        RadarConfig(),
        RadarConfig(num_tx=1, num_rx=4, num_chirps=64, frame_rate_hz=10.0),
        RadarConfig(slope_hz_per_s=29.982e12, sample_rate_hz=10e6, if_highpass_hz=350e3),
    ):
        back = radar_config_from_ti_cfg(ti_cfg_from_radar_config(config))
        for name in (*MAP_FIELDS, "frame_rate_hz", "if_highpass_hz"):
            assert getattr(back, name) == getattr(config, name), name


# --- refusals: one line naming the line, the command and the field -------------------------------
REFUSALS = [
    ("3 TX", {"l5": "channelCfg 15 7 0"}, ["line 5", "channelCfg txChannelEn 7", "elevation"]),
    ("real ADC", {"l6": "adcCfg 2 0"}, ["line 6", "adcCfg adcOutputFmt 0", "real"]),
    ("complex 2x", {"l6": "adcCfg 2 2"}, ["line 6", "adcCfg adcOutputFmt 2"]),
    ("12-bit", {"l6": "adcCfg 0 1"}, ["line 6", "adcCfg numADCBits 0"]),
    ("real adcbuf", {"l7": "adcbufCfg 1 0 1 1"}, ["line 7", "adcbufCfg adcOutputFmt 1", "real"]),
    (
        "sample rate over the ADC/IF limit",
        {"l8": "profileCfg 0 77 7 6 57 0 0 70 1 256 20000 0 0 30"},
        ["line 8", "profileCfg digOutSampleRate 20000", "18750 ksps", "IF bandwidth 15 MHz"],
    ),
    (
        "sampling past the ramp end",
        {"l8": "profileCfg 0 77 7 6 50 0 0 70 1 256 5209 0 0 30"},
        ["line 8", "profileCfg rampEndTime 50", "55.15 us"],
    ),
    (
        "sweep past 81 GHz",
        {"l8": "profileCfg 0 79 7 6 57 0 0 70 1 256 5209 0 0 30"},
        ["line 8", "profileCfg rampEndTime 57", "82.99 GHz"],
    ),
    (
        "negative slope",
        {"l8": "profileCfg 0 77 7 6 57 0 0 -70 1 256 5209 0 0 30"},
        ["line 8", "profileCfg freqSlopeConst -70"],
    ),
    (
        "frame with an undefined chirp",
        {"l11": "frameCfg 0 2 128 0 200 1 0"},
        ["line 11", "frameCfg chirpEndIndex 2", "chirp 2"],
    ),
    (
        "frame longer than its period",
        {"l11": "frameCfg 0 1 128 0 10 1 0"},
        ["line 11", "frameCfg framePeriodicity 10", "16.384 ms"],
    ),
    ("odd loops", {"l11": "frameCfg 0 1 127 0 200 1 0"}, ["line 11", "numLoops 127", "even"]),
    ("two TX in one chirp", {"l10": "chirpCfg 1 1 0 0 0 0 0 5"}, ["line 10", "txEnable 5"]),
    (
        "descending TDM order",
        {"l9": "chirpCfg 0 0 0 0 0 0 0 4", "l10": "chirpCfg 1 1 0 0 0 0 0 1"},
        ["line 10", "chirpCfg txEnable 1", "ascending"],
    ),
    (
        "TX not enabled",
        {"l5": "channelCfg 15 1 0"},
        ["line 10", "chirpCfg txEnable 4", "disables"],
    ),
    (
        "chirp variation",
        {"l10": "chirpCfg 1 1 0 0 5 0 0 4"},
        ["line 10", "chirpCfg freqSlopeVar 5", "identical"],
    ),
    ("two TX, two RX", {"l5": "channelCfg 3 5 0"}, ["line 5", "rxChannelEn 3", "all 4 RX"]),
    ("gap in the RX", {"l5": "channelCfg 9 5 0"}, ["line 5", "rxChannelEn 9", "adjacent"]),
    ("BPM", {"l15": "bpmCfg -1 1 0 1"}, ["line 15", "bpmCfg enabled 1", "BPM"]),
    ("continuous mode", {"l4": "dfeDataOutputMode 2"}, ["line 4", "modeType 2", "continuous"]),
    ("advanced frame", {"l15": "advFrameCfg 2 0 0 1 0"}, ["line 15", "advFrameCfg"]),
    (
        "unknown command",
        {"l15": "clutterRemoval_ 0"},
        ["line 15", "unknown command clutterRemoval_"],
    ),
    (
        "too few values",
        {"l8": "profileCfg 0 77 7 6 57"},
        ["line 8", "profileCfg takes 14 values", "got 5"],
    ),
    (
        "not an integer",
        {"l11": "frameCfg 0 1 12x8 0 200 1 0"},
        ["line 11", "frameCfg numLoops must be an integer", "'12x8'"],
    ),
    (
        "not a number",
        {"l8": "profileCfg 0 nan 7 6 57 0 0 70 1 256 5209 0 0 30"},
        ["line 8", "profileCfg startFreq must be a number", "'nan'"],
    ),
    (
        "a second profile",
        {"l15": "profileCfg 1 77 7 6 57 0 0 70 1 256 5209 0 0 30"},
        ["line 15", "a second profileCfg", "line 8"],
    ),
    ("no frame", {"l11": "% frameCfg removed"}, ["no frameCfg"]),
]


@pytest.mark.parametrize("replace, words", [r[1:] for r in REFUSALS], ids=[r[0] for r in REFUSALS])
def test_refusals_are_one_line_naming_line_command_and_field(replace, words):
    with pytest.raises(TiCfgError) as info:
        parse_ti_cfg(demo(**replace), source="TI cfg bad.cfg")
    message = str(info.value)
    assert "\n" not in message and message.startswith("TI cfg bad.cfg"), message
    for word in words:
        assert word in message, (word, message)


@pytest.mark.parametrize(
    "config, words",
    [
        (RadarConfig(if_highpass_hz=0.0), ["if_highpass_hz 0", "hpfCornerFreq1"]),
        (RadarConfig(sample_rate_hz=6.2405e6), ["sample_rate_hz", "whole ksps"]),
        (RadarConfig(num_tx=3, num_chirps=64), ["num_tx 3", "azimuth TX"]),
        (RadarConfig(sample_rate_hz=20e6, num_samples=128), ["digOutSampleRate 20000"]),
    ],
)
def test_export_refuses_what_the_device_cannot_run(config, words):
    with pytest.raises(TiCfgError) as info:
        ti_cfg_from_radar_config(config)
    for word in words:
        assert word in str(info.value), (word, str(info.value))


# --- CLI ---------------------------------------------------------------------------------------
def test_cli_import_ti_prints_the_config_json(capsys):
    rc, out, err = run_cli(capsys, "config", "import-ti", TABLE1)
    assert rc == 0, err
    assert RadarConfig.from_dict(json.loads(out)) == RadarConfig()
    assert "128 chirps x 2 TX (TX0, TX2) x 4 RX x 256 samples, 5 Hz" in err


def test_cli_import_then_export_round_trips_through_files(capsys, tmp_path):
    cfg = tmp_path / "demo.cfg"
    cfg.write_text(demo(), encoding="utf-8")
    js = tmp_path / "demo.json"
    rc, out, err = run_cli(capsys, "config", "import-ti", cfg, "--out", js)
    assert rc == 0 and out == "", err
    rc, _, err = run_cli(capsys, "config", "import-ti", cfg, "--out", js)
    assert_one_line_error(rc, err, str(js), "--overwrite")
    back = tmp_path / "back.cfg"
    rc, _, err = run_cli(capsys, "config", "export-ti", "--config", js, "--out", back)
    assert rc == 0, err
    assert back.read_text().splitlines() == parse_ti_cfg(demo()).config.extra["ti_cfg"]["commands"]


def test_cli_export_ti_default_is_the_shipped_file(capsys, tmp_path):
    out = tmp_path / "t1.cfg"
    rc, _, err = run_cli(capsys, "config", "export-ti", "--out", out)
    assert rc == 0, err
    assert out.read_bytes() == TABLE1.read_bytes()
    rc, _, err = run_cli(capsys, "config", "export-ti", "--out", out)
    assert_one_line_error(rc, err, "exists", "--overwrite")
    rc, _, err = run_cli(capsys, "config", "export-ti", "--out", tmp_path / "t1.txt")
    assert_one_line_error(rc, err, "must be a file name ending in .cfg")


def test_cli_errors_are_one_line(capsys, tmp_path):
    bad = tmp_path / "bad.cfg"
    bad.write_text(demo(l5="channelCfg 15 7 0"), encoding="utf-8")
    rc, out, err = run_cli(capsys, "config", "import-ti", bad)
    assert out == ""
    assert_one_line_error(rc, err, f"TI cfg {bad} line 5", "channelCfg txChannelEn 7")
    rc, _, err = run_cli(capsys, "config", "import-ti", tmp_path / "none.cfg")
    assert_one_line_error(rc, err, "does not exist")
    rc, _, err = run_cli(capsys, "config", "import-ti", tmp_path)
    assert_one_line_error(rc, err, "is a directory")
    js = tmp_path / "c.json"
    js.write_text(json.dumps({"if_highpass_hz": 0.0}))
    x = tmp_path / "x.cfg"
    rc, _, err = run_cli(capsys, "config", "export-ti", "--config", js, "--out", x)
    assert_one_line_error(rc, err, "hpfCornerFreq1")
    assert not (tmp_path / "x.cfg").exists()
    rc, _, err = run_cli(capsys, "config", "import-ti", TABLE1, "--device", "xwr99xx")
    assert_one_line_error(rc, err, "--device")


def test_the_cli_device_names_are_the_modules():
    """cmd_config lists the devices itself (building the parser must not import numpy:
    test_docs_match_code); they must be ti_cfg's."""
    from radar_repr_ros.cli.cmd_config import DEVICE_NAMES
    from radar_repr_ros.config.ti_cfg import DEVICES

    assert sorted(DEVICE_NAMES) == sorted(DEVICES)
