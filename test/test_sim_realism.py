"""The ``lab`` realism profile against hand-derived predictions, in both directions: each error
source does what its physics says, and the clean ``ideal`` world stays clean."""

import math

import numpy as np
import pytest

from radar_repr_ros.config import RadarConfig
from radar_repr_ros.dsp import range_azimuth_map
from radar_repr_ros.sim.realism import IDEAL, LAB, Realism, realism_profile
from radar_repr_ros.sim.synth import FrameImpairments, FrameScatterers, SimOptions, synthesize_cube

CFG = RadarConfig()
ANGLE_BIN = math.pi / CFG.num_angle_bins
NOISY = SimOptions(thermal_noise=True, leakage=False, propellers=False, quantize=False)


def _capon_angle(channel_gain, theta=0.0, r0=3.0, seed=0):
    """Capon (package DSP) azimuth of one point target seen through ``channel_gain`` (V,)."""
    t = CFG.chirp_start_times_s() + CFG.adc_start_time_s
    scat = FrameScatterers(
        np.array([300.0 + 0j]), np.full((1,) + t.shape, r0), np.array([math.sin(theta)])
    )
    cube = synthesize_cube(
        CFG, scat, np.random.default_rng(seed), NOISY, FrameImpairments(channel_gain=channel_gain)
    )
    ra = range_azimuth_map(cube.astype(np.complex64), CFG)
    k_r = round(r0 / CFG.range_resolution_m)
    row = ra[k_r - 1 : k_r + 2].max(axis=0)
    return float(CFG.angle_bins_rad[int(np.argmax(row))])


@pytest.mark.parametrize("delta_deg", [-20.0, 12.0, 30.0])
def test_linear_channel_phase_ramp_shifts_the_capon_angle_by_asin_delta_over_pi(delta_deg):
    """Element v carries exp(-j pi v sin(theta)) (lambda/2); an uncalibrated ramp exp(j delta v)
    turns that into exp(-j pi v (sin(theta) - delta/pi)): the peak moves to asin(sin(theta) -
    delta / pi), e.g. -0.1113 rad for delta = 20 deg at broadside."""
    delta = math.radians(delta_deg)
    v = np.arange(CFG.num_virtual)
    for theta in (0.0, math.radians(25)):
        expected = math.asin(math.sin(theta) - delta / math.pi)
        measured = _capon_angle(np.exp(1j * delta * v), theta)
        calibrated = _capon_angle(None, theta)
        assert abs(measured - expected) <= 0.75 * ANGLE_BIN, (delta_deg, theta, measured, expected)
        assert abs(calibrated - theta) <= 0.75 * ANGLE_BIN
        assert abs(measured - calibrated) >= 0.5 * abs(
            math.asin(delta / math.pi)
        )  # a real shift, not noise


def test_the_lab_board_biases_the_angle_by_its_phase_ramp():
    """The lab board's per-channel phases are not linear; their least-squares slope over the 8
    elements predicts the bias (asin(slope / pi)) to within about a bin."""
    gains = LAB.channel_gains(CFG.num_tx, CFG.num_rx)
    phase = np.unwrap(np.angle(gains))
    slope = np.polyfit(np.arange(CFG.num_virtual), phase, 1)[0]
    expected = -math.asin(slope / math.pi)
    assert abs(expected) > ANGLE_BIN  # the board is visibly uncalibrated
    measured = np.median([_capon_angle(gains, 0.0, seed=s) for s in range(3)])
    assert abs(measured - expected) <= 1.5 * ANGLE_BIN


def test_profiles_by_name_and_ideal_is_clean():
    assert realism_profile("ideal") is IDEAL and realism_profile("lab") is LAB
    assert realism_profile(LAB) is LAB
    with pytest.raises(ValueError, match="unknown realism profile"):
        realism_profile("outdoor")
    assert IDEAL.channel_gains(2, 4) is None and IDEAL.iq_coefficients(4) is None
    assert np.all(IDEAL.stamp_offsets_s(10, 1) == 0)
    assert isinstance(Realism().to_dict(), dict)


def test_phase_noise_figure_by_hand():
    """-95 dBc/Hz at 1 MHz with a 1/f^2 slope is white frequency noise of (2 pi 1 MHz)^2 10^-9.5
    (rad/s)^2/Hz; over fs = 6.24 MHz its std is 2 pi 1e6 sqrt(10^-9.5 * 6.24e6) = 2.79e5 rad/s,
    so a target at 2 m (tau = 13.3 ns) sees 3.7 mrad of phase jitter per sample."""
    sigma = LAB.frequency_noise_std_rad_s(CFG.sample_rate_hz)
    assert sigma == pytest.approx(2 * math.pi * 1e6 * math.sqrt(10**-9.5 * 6.24e6), rel=1e-9)
    assert sigma == pytest.approx(2.79e5, rel=0.01)


def test_iq_imbalance_makes_an_image_at_the_negative_beat_frequency():
    """y = mu x + nu conj(x): a tone at +f gets an image at -f of relative power |nu / mu|^2,
    about (eps^2 + phi^2) / 4 (-28 dB for 0.5 dB / 3 deg)."""
    mu, nu = LAB.iq_coefficients(CFG.num_rx)
    r0 = 3.0
    t = CFG.chirp_start_times_s() + CFG.adc_start_time_s
    scat = FrameScatterers(np.array([1000.0 + 0j]), np.full((1,) + t.shape, r0), np.array([0.0]))
    opts = SimOptions(thermal_noise=False, leakage=False, propellers=False, quantize=False)
    cube = synthesize_cube(
        CFG.replace(if_highpass_hz=0.0), scat, None, opts, FrameImpairments(iq=(mu, nu))
    )
    spec = np.abs(np.fft.fft(cube[:, 0], axis=1)).mean(axis=0)
    k = round(r0 / CFG.range_resolution_m)
    measured_db = 20 * math.log10(spec[CFG.num_samples - k] / spec[k])
    assert measured_db == pytest.approx(20 * math.log10(abs(nu[0] / mu[0])), abs=0.5)
    eps, phi = 10 ** (0.5 / 20) - 1, math.radians(3.0)
    assert measured_db == pytest.approx(10 * math.log10((eps**2 + phi**2) / 4), abs=1.0)


def _hover(x, yaw, z=1.4, duration=3.0):
    from radar_repr_ros.sim.trajectory import Trajectory

    t = np.arange(0, duration, 0.01)
    return Trajectory(
        t,
        np.column_stack([np.full_like(t, x), np.zeros_like(t), np.full_like(t, z)]),
        np.column_stack([np.zeros_like(t), np.zeros_like(t), np.full_like(t, yaw)]),
    )


def test_lab_wall_distance_over_estimate_grows_with_yaw():
    """The lab room, hovering 4 m from the end wall (radar 3.88 m): squarely the specular foot
    wins (error ~ 0); yawed by 35 deg the mirror foot is 35 deg off the boresight and the diffuse
    wall along it wins, so the error grows towards the boresight range d / cos(35) - d = 0.86 m;
    the lab mount is misaligned by up to ~3 sigma = 6 deg, so the bound is d / cos(41) - d = 1.26 m
    (+2 range cells)."""
    from radar_repr_ros.dsp import range_azimuth_map
    from radar_repr_ros.sim.scenarios import build_scenario
    from radar_repr_ros.sim.synth import FrameSimulator
    from radar_repr_ros.tasks.baselines import wall_distance

    d = 5.0 - 1.0 - 0.12  # wall at x = 5, base_link at x = 1, radar 0.12 m ahead of it
    med = {}
    for yaw_deg in (0, 35):
        errs = []
        for seed in (21, 22, 23):
            scene = build_scenario("wall", 5, seed, CFG, realism="lab").scene
            sim = FrameSimulator(
                CFG, scene, _hover(1.0, math.radians(yaw_deg)), start_time_s=0.5, realism="lab"
            )
            for k in range(2):
                iq = sim.frame(k)[0]
                cube = iq[..., 0].astype(np.float32) + 1j * iq[..., 1].astype(np.float32)
                errs.append(float(wall_distance(range_azimuth_map(cube, CFG), CFG)) - d)
        med[yaw_deg] = float(np.median(errs))
    bound = (
        d / math.cos(math.radians(35 + 3 * LAB.mount_error_deg)) - d + 2 * CFG.range_resolution_m
    )
    assert abs(med[0]) <= 2 * CFG.range_resolution_m
    assert 0.3 <= med[35] <= bound
    assert med[35] - med[0] >= 0.3


@pytest.mark.slow
def test_lab_wall_flight_has_outliers_and_a_yaw_dependent_over_estimate(tmp_path):
    """A lab wall flight: most frames are near the truth, some are outliers (clutter, the side
    walls in the U-turns, the door), and among the inliers the median error is larger where the
    drone is yawed more than 20 deg off the wall than where it is within 12 deg."""
    from radar_repr_ros.bag.reader import RadarBagReader
    from radar_repr_ros.geometry import yaw_of_quat
    from radar_repr_ros.sim.generate import simulate_bag
    from radar_repr_ros.tasks.evaluate import evaluate_bag
    from radar_repr_ros.tasks.ground_truth import interpolate_poses

    path = tmp_path / "wall"
    simulate_bag("wall", 100, 7, path)
    ev = evaluate_bag(path)
    with RadarBagReader(path) as reader:
        pose_ns, pos, quat = reader.read_poses()
        stamps = np.array([s for s, _ in reader.iter_frames(complex_=False)])
    _p, q, _v = interpolate_poses(
        pose_ns, pos, quat, stamps + round(CFG.active_frame_time_s / 2 * 1e9)
    )
    yaw = np.abs(np.angle(np.exp(1j * np.asarray(yaw_of_quat(q)))))
    off_deg = np.degrees(np.minimum(yaw, math.pi - yaw))  # 0 = facing an end wall squarely
    m = ev.valid["distance"]
    err = (ev.estimates["radar"]["distance"] - ev.truth["distance"])[m]
    off_deg = off_deg[m]
    outliers = np.abs(err) > 1.0
    assert 0.03 <= outliers.mean() <= 0.5
    inl = ~outliers
    lo_cut, hi_cut = np.percentile(off_deg[inl], [33, 67])
    low, high = inl & (off_deg <= lo_cut), inl & (off_deg >= hi_cut)
    corr = np.corrcoef(off_deg[inl], err[inl])[0, 1]
    print(
        f"inliers {inl.sum()}, outliers {outliers.mean():.2f}, corr {corr:.2f},"
        f" median error {np.median(err[low]):.3f} m at <= {lo_cut:.0f} deg,"
        f" {np.median(err[high]):.3f} m at >= {hi_cut:.0f} deg"
    )
    assert corr > 0.3  # was -0.10 before the lab profile
    assert np.median(err[high]) > np.median(err[low]) + 0.1


def _tone_cube(r0, amp=2000.0, imp=None, rng=None):
    t = CFG.chirp_start_times_s() + CFG.adc_start_time_s
    scat = FrameScatterers(np.array([amp + 0j]), np.full((1,) + t.shape, r0), np.array([0.0]))
    opts = SimOptions(thermal_noise=False, leakage=False, propellers=False, quantize=False)
    return synthesize_cube(CFG.replace(if_highpass_hz=0.0), scat, rng, opts, imp)


def test_phase_noise_is_range_correlated():
    """The beat sees phi(t) - phi(t - tau) ~ tau w(t): the added skirt's rms is amplitude x tau x
    sigma_w, so 8 m against 1 m gives 8x the rms (18 dB), and 1 m at 2000 counts gives
    2000 * 6.67 ns * 2.79e5 rad/s = 3.7 counts."""
    sigma = LAB.frequency_noise_std_rad_s(CFG.sample_rate_hz)
    rng = np.random.default_rng(5)
    w = rng.standard_normal((CFG.num_chirps * CFG.num_tx, CFG.num_samples)).astype(
        np.float32
    ) * np.float32(sigma)
    skirt = {}
    for r0 in (1.0, 8.0):
        clean = _tone_cube(r0)
        noisy = _tone_cube(
            r0, imp=FrameImpairments(frequency_noise=w), rng=np.random.default_rng(0)
        )
        skirt[r0] = float(np.sqrt(np.mean(np.abs(noisy - clean) ** 2)))
    tau1 = 2 * 1.0 / 299_792_458.0
    assert skirt[1.0] == pytest.approx(2000 * tau1 * sigma, rel=0.03)
    assert skirt[8.0] / skirt[1.0] == pytest.approx(8.0, rel=0.03)


def test_chirp_start_jitter_turns_the_beat_phase_by_2_pi_f_if_dt():
    """A chirp whose ramp starts 1.1 ns late meets the ADC 55 kHz lower: its beat phase turns by
    -2 pi f_IF 1.1 ns, -0.0346 rad for a target at f_IF = 5 MHz (7.5 m), 0 for the others."""
    r0 = 5e6 * 299_792_458.0 / (2 * CFG.slope_hz_per_s)
    delay = np.zeros(CFG.num_chirps * CFG.num_tx)
    delay[::3] = 1.1e-9
    clean = _tone_cube(r0)
    late = _tone_cube(r0, imp=FrameImpairments(chirp_delay_s=delay))
    k = round(r0 / CFG.range_resolution_m)
    ratio = np.fft.fft(late, axis=2)[:, :, k] / np.fft.fft(clean, axis=2)[:, :, k]  # (C, V)
    turned = (
        np.angle(ratio).reshape(CFG.num_chirps, CFG.num_tx, CFG.num_rx).reshape(-1, CFG.num_rx)
    )
    expected = -2 * math.pi * 5e6 * delay
    np.testing.assert_allclose(turned, np.repeat(expected[:, None], CFG.num_rx, 1), atol=2e-4)


def test_lab_geometry_and_stamp_errors_are_hidden_from_the_bag():
    """The lab mount is misaligned by degrees and the reflector's phase centre sits at its apex,
    5.8 cm behind the MOCAP origin (along -axis), but the scene the bag records keeps the nominal
    ones; frame stamps are late by the logger's latency (12 ms + jitter + spikes), never early."""
    from radar_repr_ros.sim.generate import scenario_simulator

    setup, sim, stamp_err = scenario_simulator("target", 200, 3, CFG)
    nominal = setup.scene.radar_mount
    assert sim.mount is not nominal and np.array_equal(
        setup.scene.to_dict()["radar_mount"]["rotation_xyzw"], nominal.rotation_xyzw
    )
    rel = sim.mount.rotation.T @ nominal.rotation
    angle = math.degrees(math.acos(np.clip((np.trace(rel) - 1) / 2, -1, 1)))
    assert 0.2 < angle < 6 * LAB.mount_error_deg
    pts = sim.scatterers.positions[
        [i for i, n in enumerate(sim.scatterers.names) if n == "corner_reflector"]
    ]
    assert len(pts) == LAB.reflector_facets
    assert pts[0][0] == pytest.approx(-LAB.reflector_offset_m, abs=4 * LAB.reflector_offset_std_m)
    assert np.all(stamp_err >= 0) and np.all(stamp_err <= 0.09)
    assert np.median(stamp_err) == pytest.approx(LAB.stamp_latency_s, abs=0.004)
    ideal = scenario_simulator("target", 200, 3, CFG, realism="ideal")
    assert ideal[1].mount is ideal[0].scene.radar_mount and not np.any(ideal[2])
