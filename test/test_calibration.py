"""Array calibration (``dsp/calibration.py``, ``radar-repr calibrate``, ``RadarDSP(calibration=)``)
against numbers derived by hand from the ``lab`` board of ``sim/realism.py``.

The lab board's errors per virtual channel ``v = tx * 4 + rx`` (realism.LAB):

* TX / RX chains: rx_phase_deg (0, -1.5, -14, -14.5), tx_phase_deg (0, -19); rx_gain_db
  (0, -0.5, 0.3, -0.4), tx_gain_db (0, -0.3);
* the I/Q mixer of each RX: ``y = mu x + nu conj(x)`` with ``mu = (1 + g e^-jp) / 2`` for
  iq_gain_db (0.5, -0.4, 0.3, -0.6) and iq_phase_deg (3, -2, 4, 2.5).  At the reflector's
  positive beat frequency ``mu`` is one more complex gain per RX (``nu conj(x)`` sits at the
  negative frequency): g = 10^(0.5/20) = 1.0593, p = 3 deg gives mu = (1 + 1.0578 - 0.0554j) / 2,
  arg -1.5432 deg, |mu| +0.2506 dB; likewise RX1..3: +0.9770 / -2.0345 / -1.2068 deg and
  -0.1990 / +0.1460 / -0.2969 dB.

Sum per channel: phase rx + mu = (-1.5432, -0.5230, -16.0345, -15.7068) deg, plus -19 deg on
TX1; gain (0.2506, -0.6990, 0.4460, -0.6969) dB, plus -0.3 dB on TX1.  TI's coefficient undoes
each channel's phase and scales every channel down to the weakest (v = 5, -0.999 dB), so
relative to channel 0 the correction's phase is minus the error's and its magnitude is
``-0.999 dB - error``.  The range bias is LAB.range_bias_m = 40 mm.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from helpers.cli import assert_one_line_error, run_cli

from radar_repr_ros.bag.reader import RadarBagReader
from radar_repr_ros.config import RadarConfig
from radar_repr_ros.dsp import RadarDSP
from radar_repr_ros.dsp.calibration import ArrayCalibration, CalibrationError, estimate_calibration
from radar_repr_ros.sim.generate import simulate_bag
from radar_repr_ros.sim.realism import LAB

CFG = RadarConfig()
# relative to channel 0, from the module docstring's arithmetic
EXPECTED_CORRECTION_DEG = np.array(
    [0.0, -1.0202, 14.4913, 14.1636, 19.0, 17.9798, 33.4913, 33.1636]
)
EXPECTED_CORRECTION_DB = np.array(
    [-1.2496, -0.3000, -1.4450, -0.3021, -0.9496, 0.0, -1.1450, -0.0021]
)


def test_the_hand_derivation_uses_the_lab_boards_values():
    """The docstring's inputs are the profile's: a change of LAB must revisit this module."""
    assert LAB.rx_phase_deg == (0.0, -1.5, -14.0, -14.5) and LAB.tx_phase_deg == (0.0, -19.0)
    assert LAB.rx_gain_db == (0.0, -0.5, 0.3, -0.4) and LAB.tx_gain_db == (0.0, -0.3)
    assert LAB.iq_gain_db == (0.5, -0.4, 0.3, -0.6) and LAB.iq_phase_deg == (3.0, -2.0, 4.0, 2.5)
    assert LAB.range_bias_m == 0.04


def _calibrate(bag_path):
    with RadarBagReader(bag_path) as bag:
        block = bag.scene["calibration"]
        cubes = [cube for _, cube in bag.iter_frames()]
        cal = estimate_calibration(cubes, bag.config, block["range_m"])
    return cal, block, cubes


@pytest.fixture(scope="module")
def lab_bench(tmp_path_factory):
    path = tmp_path_factory.mktemp("cal") / "lab"
    simulate_bag("calibration", 2, 3, path, realism="lab")
    return (path, *_calibrate(path))


@pytest.fixture(scope="module")
def ideal_bench(tmp_path_factory):
    path = tmp_path_factory.mktemp("cal") / "ideal"
    simulate_bag("calibration", 2, 4, path, realism="ideal")
    return (path, *_calibrate(path))


def _relative(correction):
    rel = correction / correction[0]
    return np.degrees(np.angle(rel)), 20 * np.log10(np.abs(correction))


@pytest.mark.slow
def test_the_bench_puts_the_reflector_on_boresight_within_the_stated_ranges(lab_bench):
    _, cal, block, _ = lab_bench
    assert 2.0 <= block["range_m"] <= 5.0 and block["azimuth_rad"] == 0.0
    assert cal.source["peak_to_floor_db"] > 50


@pytest.mark.slow
def test_calibration_recovers_the_lab_boards_channel_errors_within_1_deg(lab_bench):
    _, cal, _, _ = lab_bench
    phase_deg, gain_db = _relative(cal.channel_correction)
    np.testing.assert_allclose(phase_deg, EXPECTED_CORRECTION_DEG, atol=1.0)
    np.testing.assert_allclose(gain_db, EXPECTED_CORRECTION_DB, atol=0.05)
    assert int(np.argmax(np.abs(cal.channel_correction))) == 5  # the weakest channel keeps |c|=1
    assert abs(np.abs(cal.channel_correction).max() - 1.0) < 1e-12


@pytest.mark.slow
def test_calibration_recovers_the_lab_range_bias_within_5_mm(lab_bench):
    _, cal, block, _ = lab_bench
    assert abs(cal.range_bias_m - 0.040) <= 0.005
    assert abs(cal.source["measured_range_m"] - (block["range_m"] + 0.040)) <= 0.005


@pytest.mark.slow
def test_an_ideal_board_needs_no_correction(ideal_bench):
    _, cal, _, _ = ideal_bench
    phase_deg, gain_db = _relative(cal.channel_correction)
    np.testing.assert_allclose(phase_deg, 0.0, atol=0.5)
    np.testing.assert_allclose(gain_db, 0.0, atol=0.05)
    assert abs(cal.range_bias_m) <= 0.005


def _boresight_angle(dsp, cube, range_m):
    """Capon azimuth (rad) of the reflector: the RA row at its range, parabola through the
    peak bin and its neighbours."""
    ra = dsp.ra(cube)
    row = ra[round(range_m / CFG.range_resolution_m)].astype(np.float64)
    j = int(np.argmax(row))
    a, b, c = np.log(row[j - 1 : j + 2])
    return (j - CFG.num_angle_bins // 2 + 0.5 * (a - c) / (a - 2 * b + c)) * (
        math.pi / CFG.num_angle_bins
    )


@pytest.mark.slow
def test_the_calibrated_capon_map_sees_the_boresight_reflector_at_0_rad(lab_bench):
    """Uncalibrated, the lab board's phase ramp moves the boresight reflector by about +0.03 rad
    (realism.LAB's comment; test_sim_realism checks it); calibrated it sits at 0."""
    _, cal, block, cubes = lab_bench
    r = block["range_m"] + cal.range_bias_m  # the bin the board sees it in
    raw = _boresight_angle(RadarDSP(CFG), cubes[0], r)
    calibrated = _boresight_angle(RadarDSP(CFG, calibration=cal), cubes[0], r)
    assert raw > 0.015
    assert abs(calibrated) < 0.003


@pytest.mark.slow
def test_radar_dsp_applies_the_correction_before_both_engines(lab_bench):
    _, cal, _, cubes = lab_bench
    cube = cubes[1]
    for engine in ("reference", "fused"):
        with_cal = RadarDSP(CFG, engine=engine, calibration=cal).maps(cube)
        by_hand = RadarDSP(CFG, engine=engine).maps(cal.apply(cube))
        for got, want in zip(with_cal, by_hand, strict=True):
            np.testing.assert_allclose(got, want, rtol=1e-6, atol=0)
    y = np.ones((3, CFG.num_virtual, CFG.num_chirps), np.complex64)
    np.testing.assert_allclose(cal.apply(y, axis=-2)[0, :, 0], cal.channel_correction, rtol=1e-6)


@pytest.mark.slow
def test_radar_dsp_refuses_a_calibration_of_another_array(lab_bench):
    _, cal, _, _ = lab_bench
    other = RadarConfig(num_tx=1, num_rx=4)
    with pytest.raises(CalibrationError, match="2 TX x 4 RX"):
        RadarDSP(other, calibration=cal)
    with pytest.raises(ValueError, match="ArrayCalibration"):
        RadarDSP(CFG, calibration={"range_bias_m": 0.0})


def test_noise_alone_is_no_calibration_reflector():
    rng = np.random.default_rng(0)
    noise = (rng.normal(size=CFG.cube_shape) + 1j * rng.normal(size=CFG.cube_shape)) * 10
    with pytest.raises(CalibrationError, match="no calibration reflector near 3.00 m"):
        estimate_calibration([noise.astype(np.complex64)], CFG, 3.0)
    with pytest.raises(CalibrationError, match="outside the radar"):
        estimate_calibration([noise.astype(np.complex64)], CFG, 40.0)


@pytest.mark.slow
def test_calibrate_cli_writes_the_file_and_the_ti_line(lab_bench, tmp_path, capsys):
    path, cal, _, _ = lab_bench
    out = tmp_path / "board.json"
    rc, stdout, err = run_cli(capsys, "calibrate", path, "--out", out)
    assert rc == 0, err
    assert "range bias +40" in err or "range bias +39" in err or "range bias +41" in err, err
    line = stdout.strip().split()
    # bias, then 3 TX x 4 RX (Re, Im) pairs of the IWR1443, TX-major: the array's TX0 and TX1
    # are the chip's azimuth TX0 and TX2; the elevation TX1 (unused here) at unity
    assert line[0] == "compRangeBiasAndRxChanPhase" and len(line) == 2 + 24
    values = np.array(line[1:], float)
    assert abs(values[0] - cal.range_bias_m) < 1e-4
    pairs = values[1:].reshape(3, 4, 2)
    got = pairs[[0, 2], :, 0] + 1j * pairs[[0, 2], :, 1]
    np.testing.assert_allclose(got.ravel(), cal.channel_correction, atol=3e-5)
    np.testing.assert_allclose(pairs[1], [[0.99997, 0.0]] * 4)
    loaded = ArrayCalibration.load(out)
    np.testing.assert_allclose(loaded.channel_correction, cal.channel_correction, rtol=1e-12)
    assert loaded.range_bias_m == pytest.approx(cal.range_bias_m, abs=1e-12)
    assert json.loads(out.read_text())["ti_cli"].split()[:2] == line[:2]
    # an existing output is refused without --overwrite
    rc, _, err = run_cli(capsys, "calibrate", path, "--out", out)
    assert_one_line_error(rc, err, "exists", "--overwrite")


@pytest.mark.slow
def test_calibrate_cli_refuses_a_bag_without_a_calibration_reflector(tmp_path, capsys):
    bag = tmp_path / "target"
    simulate_bag("target", 1, 0, bag, realism="ideal")
    out = tmp_path / "x.json"
    rc, _, err = run_cli(capsys, "calibrate", bag, "--out", out)
    assert_one_line_error(rc, err, str(bag), "no calibration reflector")
    assert not out.exists()
    # a wrong surveyed range: nothing within the search window there
    rc, _, err = run_cli(capsys, "calibrate", bag, "--out", out, "--range", "15")
    assert_one_line_error(rc, err, str(bag), "no calibration reflector near 15.00 m")
    assert not out.exists()


@pytest.mark.parametrize(
    "content, words",
    [
        ("{", "cannot read calibration file"),
        ('{"format": "other"}', "is not a calibration file"),
        (
            '{"format": "radar_repr_ros/array-calibration/1", "num_tx": 2, "num_rx": 4, '
            '"range_bias_m": 0.0, "channel_correction": [[1, 0]]}',
            "1 channel coefficients for 2 TX x 4 RX",
        ),
        ("[" * 100_000, "cannot read calibration file"),
    ],
)
def test_a_bad_calibration_file_is_one_clear_error(tmp_path, content, words):
    path = tmp_path / "bad.json"
    path.write_text(content)
    with pytest.raises(CalibrationError, match=words) as info:
        ArrayCalibration.load(path)
    assert str(path) in str(info.value)


@pytest.mark.slow
def test_the_calibrated_classical_row_reads_the_reflector_where_it_is(lab_bench):
    """On the bench (reflector at range R on boresight) the classical row reads the board's
    R + 40 mm and the phase ramp's angle; radar+cal reads R and 0 rad (sub-bin peaks)."""
    from radar_repr_ros.tasks.estimators import (
        CalibratedClassicalEstimator,
        ClassicalEstimator,
        FrameBatch,
    )

    _, cal, block, cubes = lab_bench
    batch = FrameBatch(CFG, np.arange(len(cubes), dtype=np.int64), cubes=np.stack(cubes))
    batch.rd, batch.ra = RadarDSP(CFG).maps(batch.cubes)
    raw = ClassicalEstimator(subbin=True).estimate(batch)
    calibrated = CalibratedClassicalEstimator(cal, subbin=True).estimate(batch)
    r = block["range_m"]
    np.testing.assert_allclose(raw["target_distance"], r + 0.040, atol=0.012)
    np.testing.assert_allclose(calibrated["target_distance"], r, atol=0.012)
    assert np.all(raw["target_angle"] > 0.015)
    np.testing.assert_allclose(calibrated["target_angle"], 0.0, atol=0.004)


@pytest.mark.slow
def test_evaluate_with_a_calibration_adds_the_radar_cal_row(lab_bench, tmp_path, capsys):
    path, cal, _, _ = lab_bench
    target = tmp_path / "target"
    simulate_bag("target", 2, 5, target, realism="lab")
    cal_file = tmp_path / "board.json"
    cal_file.write_text(json.dumps(cal.to_dict()))
    rc, out, err = run_cli(
        capsys, "evaluate", target, "--methods", "radar", "--calibration", cal_file,
        "--out", tmp_path / "report", "--quiet",
    )  # fmt: skip
    assert rc == 0, err
    rows = [line.split("|")[0].strip() for line in out.splitlines() if "|" in line]
    assert rows[-2:] == ["radar", "radar+cal"], out
    results = json.loads((tmp_path / "report" / "results.json").read_text())
    assert set(results["results"]) >= {"radar", "radar+cal"}, results.keys()
    rc, _, err = run_cli(
        capsys, "evaluate", target, "--calibration", tmp_path / "none.json", "--out", tmp_path
    )
    assert_one_line_error(rc, err, "--calibration", "none.json", "not a regular file")


@pytest.mark.ros
def test_dsp_node_publishes_the_maps_of_the_calibrated_channels(lab_bench, tmp_path):
    from helpers.graph import domain_ids, isolate_ros_domain, ros_context

    pytest.importorskip("rclpy")
    from rclpy.parameter import Parameter
    from sensor_msgs.msg import Image
    from std_msgs.msg import String

    from radar_repr_ros import codec
    from radar_repr_ros.nodes.dsp_node import DspNode

    _, cal, _, cubes = lab_bench
    cal_file = tmp_path / "board.json"
    cal_file.write_text(json.dumps(cal.to_dict()))
    with ros_context(next(domain_ids(isolate_ros_domain() + 171))) as ctx:
        params = [Parameter("backend", value="numpy")]
        node = DspNode(
            context=ctx,
            parameter_overrides=params + [Parameter("calibration_file", value=str(cal_file))],
        )
        try:
            published = []
            node.pub_ra.publish = published.append
            node.config._cb(String(data=CFG.to_json()))
            iq = codec.complex_to_int16_iq(cubes[0])
            msg = codec.fill_image(Image(), codec.adc_image_fields(iq))
            msg.header.stamp.sec = 3
            node._on_adc(msg)
            assert len(published) == 1 and node.diag.extra["calibrated"] == "true"
            got = codec.map_from_msg(published[0], (CFG.num_samples, CFG.num_angle_bins))
            want = RadarDSP(CFG, backend="numpy", calibration=cal).ra(
                codec.int16_iq_to_complex(iq)
            )
            np.testing.assert_allclose(got, want, rtol=1e-5)
            raw = RadarDSP(CFG, backend="numpy").ra(codec.int16_iq_to_complex(iq))
            assert not np.allclose(got, raw, rtol=1e-2)
        finally:
            node.destroy_node()
        bad = tmp_path / "bad.json"
        bad.write_text("{}")
        with pytest.raises(SystemExit, match="calibration_file: calibration file .*bad.json"):
            DspNode(
                context=ctx,
                parameter_overrides=params + [Parameter("calibration_file", value=str(bad))],
            )
