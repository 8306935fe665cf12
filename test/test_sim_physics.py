"""The FMCW simulator against physics derived by hand.

Every check uses a plain FFT written here (not the package's DSP), so a wrong sign or scale in
the simulator cannot be hidden by the same mistake in the processing.
"""

import math

import numpy as np
import pytest

from radar_repr_ros.config import SPEED_OF_LIGHT, RadarConfig
from radar_repr_ros.sim.scene import Plane, PointScatterer, RadarMount, Scene
from radar_repr_ros.sim.synth import (
    FrameScatterers,
    FrameSimulator,
    SimOptions,
    noise_std_counts,
    quantize_iq,
    received_amplitude_counts,
    synthesize_cube,
)
from radar_repr_ros.sim.trajectory import Trajectory

CFG = RadarConfig()
DR = CFG.range_resolution_m
DV = CFG.velocity_resolution_mps
NOTHING = SimOptions(
    thermal_noise=False,
    diffuse=True,
    specular=False,
    multipath=False,
    leakage=False,
    propellers=False,
    quantize=False,
    cull_integrated_snr=0.0,
)


def plain_fft_peaks(cube, cfg=CFG, fd_hz=0.0):
    """(range bin, Doppler bin (fftshifted), angle estimate rad) of the strongest target."""
    rf = np.fft.fft(cube, axis=2)
    k_r = int(np.argmax(np.abs(rf).sum(axis=(0, 1))))
    dop = np.fft.fftshift(np.fft.fft(rf[:, :, k_r], axis=0), axes=0)
    k_d = int(np.argmax(np.abs(dop).sum(axis=1)))
    # angle: TX1's elements are sampled one chirp period later; undo that Doppler phase,
    # then a fine Bartlett scan with the steering exp(-j pi v sin(theta))
    x = rf[:, :, k_r].copy()
    x[:, cfg.num_rx :] *= np.exp(-2j * np.pi * fd_hz * cfg.chirp_period_s)
    theta = np.linspace(-np.pi / 2, np.pi / 2, 3601)
    steer = np.exp(-1j * np.pi * np.arange(cfg.num_virtual)[:, None] * np.sin(theta)[None])
    power = (np.abs(x @ steer.conj()) ** 2).sum(axis=0)
    return k_r, k_d, float(theta[np.argmax(power)])


#: the config without the IF high-pass (point_cube's default)
NO_HPF = CFG.replace(if_highpass_hz=0.0)


def point_cube(r0, v, theta, amp=1000.0, cfg=NO_HPF):
    t = cfg.chirp_start_times_s() + cfg.adc_start_time_s
    scat = FrameScatterers(np.array([amp + 0j]), (r0 + v * t)[None], np.array([math.sin(theta)]))
    return synthesize_cube(cfg, scat, None, NOTHING)


@pytest.mark.parametrize(
    "r0, v, theta_deg",
    [
        (2.0, 0.0, 0.0),
        (2.0, 0.5, 20.0),
        (5.3, -1.2, -35.0),
        (0.9, 3.0, 45.0),
        (11.0, -4.0, -10.0),
        (7.7, 1.0, 60.0),
    ],
)
def test_point_target_lands_in_the_hand_derived_bins(r0, v, theta_deg):
    theta = math.radians(theta_deg)
    cube = point_cube(r0, v, theta)
    fd = 2 * v / CFG.wavelength_m
    k_r, k_d, th = plain_fft_peaks(cube, fd_hz=fd)
    # range bin round(R / dR); Doppler bin 64 + v / dv; angle theta (broadside resolution ~14 deg)
    assert abs(k_r - round(r0 / DR)) <= 1
    assert abs(k_d - (64 + round(v / DV))) <= 1
    assert abs(th - theta) < math.radians(2.0)


def test_if_highpass_filter_is_3db_down_at_its_corner():
    """First-order HPF at 175 kHz: a target whose beat frequency is the corner (R = fc c / 2S =
    0.525 m) comes out at 1/sqrt(2) amplitude and +45 deg phase; 5 m is nearly untouched; the
    leakage at 5 cm is 20 dB down."""
    r_corner = CFG.if_highpass_hz * SPEED_OF_LIGHT / (2 * CFG.slope_hz_per_s)
    assert r_corner == pytest.approx(0.5246, abs=1e-3)
    for r, gain_db in ((r_corner, -3.01), (5.0, -0.05)):
        with_hpf = point_cube(r, 0.0, 0.0, cfg=CFG)
        without = point_cube(r, 0.0, 0.0)
        ratio = np.vdot(without, with_hpf) / np.vdot(without, without)
        assert 20 * np.log10(abs(ratio)) == pytest.approx(gain_db, abs=0.02)
    assert np.angle(CFG.if_highpass_response(CFG.if_highpass_hz)) == pytest.approx(np.pi / 4)
    assert 20 * np.log10(
        abs(CFG.if_highpass_response(CFG.beat_frequency_hz(0.05)))
    ) == pytest.approx(-20.4, abs=0.2)


def test_tdm_doppler_phase_between_tx_slots():
    """Virtual element 4 (TX1, RX0) is sampled 108 us after element 0 and sits 2 lambda away:
    phase(4) - phase(0) = -4 pi sin(theta) + 2 pi f_D T_chirp."""
    r0, v, theta = 3.0, 1.3, math.radians(15)
    cube = point_cube(r0, v, theta)
    rf = np.fft.fft(cube, axis=2)[:, :, round(r0 / DR)]
    measured = np.angle(np.vdot(rf[:, 0], rf[:, 4]))  # mean phase of x4 / x0 over chirps
    fd = 2 * v / CFG.wavelength_m
    expected = -4 * np.pi * math.sin(theta) + 2 * np.pi * fd * CFG.chirp_period_s
    assert abs(np.angle(np.exp(1j * (measured - expected)))) < 0.02


def test_amplitude_follows_the_radar_equation():
    # on-bin ranges (no scalloping): peak |range FFT| = N * amplitude
    ranges = [10 * DR, 20 * DR, 40 * DR]
    peaks = []
    for r in ranges:
        amp = received_amplitude_counts(
            CFG, 1.0, r, 10 ** (CFG.antenna_gain_dbi / 10)
        )  # HPF off here
        rf = np.fft.fft(point_cube(r, 0.0, 0.0, amp=float(amp)), axis=2)
        peaks.append(np.abs(rf[0, 0]).max())
    # 1/R^2 in amplitude: doubling the range divides the peak by 4
    assert peaks[0] / peaks[1] == pytest.approx(4.0, rel=0.01)
    assert peaks[1] / peaks[2] == pytest.approx(4.0, rel=0.01)
    # absolute value by hand: P = Pt G^2 lambda^2 sigma / ((4 pi)^3 R^4),
    # counts = 32767 sqrt(P / P_fs)
    r = ranges[0]
    p_mw = 10**1.2 * (10**0.9) ** 2 * CFG.wavelength_m**2 * 1.0 / ((4 * math.pi) ** 3 * r**4)
    assert peaks[0] / CFG.num_samples == pytest.approx(
        32767 * math.sqrt(p_mw / 10**-2.0), rel=0.01
    )
    # sqrt(sigma): four times the RCS doubles the amplitude
    a1 = received_amplitude_counts(CFG, 1.0, 2.0, 1.0)
    a4 = received_amplitude_counts(CFG, 4.0, 2.0, 1.0)
    assert a4 / a1 == pytest.approx(2.0)


def _static_trajectory(duration=2.0, pos=(0, 0, 1.0), yaw=0.0, velocity=(0, 0, 0)):
    t = np.arange(0, duration, 0.01)
    p = np.asarray(pos)[None] + t[:, None] * np.asarray(velocity)[None]
    e = np.zeros((len(t), 3))
    e[:, 2] = yaw
    return Trajectory(t, p, e)


def test_noise_floor_matches_the_noise_figure_within_1_db():
    scene = Scene("empty", 3, [], [], RadarMount())
    opts = SimOptions(leakage=False, propellers=False)
    sim = FrameSimulator(CFG, scene, _static_trajectory(), options=opts, start_time_s=0.5)
    iq, clipped, _ = sim.frame(0)
    assert clipped == 0
    x = iq[..., 0].astype(float) + 1j * iq[..., 1]
    measured_dbm = 10 * math.log10(np.mean(np.abs(x) ** 2) / 32767**2) + CFG.adc_full_scale_dbm
    # k T0 = -173.98 dBm/Hz at 290 K, bandwidth fs = 6.24 MHz (complex sampling), NF = 15 dB
    expected = -173.98 + 10 * math.log10(6.24e6) + 15.0
    assert abs(measured_dbm - expected) < 1.0
    # and it is white: I and Q independent with equal power
    assert np.var(x.real) == pytest.approx(np.var(x.imag), rel=0.05)
    assert noise_std_counts(CFG) > 3  # several LSB, so quantization adds < 1%


def test_moving_drone_sees_the_doppler_of_its_own_motion():
    """Drone flying at 1.0 m/s along +x towards a reflector 4 m ahead, 25 deg to the left."""
    theta = math.radians(25)
    mount = RadarMount()
    start = np.array([0.0, 0.0, 1.0])
    t_mid = 0.5 + CFG.active_frame_time_s / 2
    radar_mid = start + np.array([1.0 * t_mid, 0, 0]) + mount.translation
    target = radar_mid + 4.0 * np.array([math.cos(theta), math.sin(theta), 0.0])
    scene = Scene("one", 1, [], [PointScatterer("p", "clutter", target, 1.0)], mount)
    sim = FrameSimulator(
        CFG,
        scene,
        _static_trajectory(pos=start, velocity=(1.0, 0, 0)),
        options=NOTHING,
        start_time_s=0.5,
    )
    cube, _, _ = sim.frame(0)
    v_radial = -1.0 * math.cos(theta)  # approaching: range decreases
    k_r, k_d, th = plain_fft_peaks(cube, fd_hz=2 * v_radial / CFG.wavelength_m)
    assert abs(k_r - round(4.0 / DR)) <= 1
    assert abs(k_d - (64 + round(v_radial / DV))) <= 1
    assert abs(th - theta) < math.radians(2.0)


def test_yawed_drone_sees_the_target_at_the_rotated_angle():
    """A yaw of +20 deg (left) moves a target straight ahead in mocap to -20 deg in radar_link."""
    mount = RadarMount(translation=[0, 0, 0])
    scene = Scene("one", 1, [], [PointScatterer("p", "clutter", [3.0, 0.0, 1.0], 1.0)], mount)
    sim = FrameSimulator(
        CFG, scene, _static_trajectory(yaw=math.radians(20)), options=NOTHING, start_time_s=0.5
    )
    cube, _, _ = sim.frame(0)
    _, _, th = plain_fft_peaks(cube)
    assert th == pytest.approx(math.radians(-20), abs=math.radians(2))


def _range_profile(cube):
    return (np.abs(np.fft.fft(cube * np.hanning(CFG.num_samples), axis=2)) ** 2).mean(axis=(0, 1))


def test_floor_clutter_starts_at_its_slant_range():
    """A floor 1.5 m below the radar returns nothing closer than 1.5 m."""
    h = 1.5
    floor = Plane("floor", "floor", [0, 0, 0], [0, 0, 1], [1, 0, 0], [8, 8], "floor")
    mount = RadarMount(translation=[0, 0, 0])
    scene = Scene("floor", 2, [floor], [], mount)
    opts = SimOptions(
        thermal_noise=False,
        specular=False,
        multipath=False,
        leakage=False,
        propellers=False,
        quantize=False,
    )
    traj = _static_trajectory(pos=(0, 0, h))
    sim = FrameSimulator(CFG, scene, traj, options=opts, start_time_s=0.5)
    prof = _range_profile(sim.frame(0)[0])
    first = round(h / DR)
    assert prof[: first - 3].max() < 1e-3 * prof[first:].max()
    assert prof[first : first + 40].max() > 1e3 * prof[: first - 3].max()


def test_multipath_ghost_at_twice_the_wall_distance():
    """A metal wall 2.2 m ahead: the direct specular return at 2.2 m and a wall-drone-wall ghost at
    4.4 m whose Doppler is twice the direct one."""
    d, v = 2.2, 0.8
    wall = Plane("w", "wall", [0, 0, 1.5], [-1, 0, 0], [0, 1, 0], [4, 1.5], "metal")
    mount = RadarMount(translation=[0, 0, 0])
    t_mid = 0.5 + CFG.active_frame_time_s / 2
    start = (-d - v * t_mid, 0, 1.5)
    scene = Scene("ghost", 4, [wall], [], mount)
    opts = SimOptions(
        thermal_noise=False, diffuse=False, leakage=False, propellers=False, quantize=False
    )
    sim = FrameSimulator(
        CFG,
        scene,
        _static_trajectory(pos=start, velocity=(v, 0, 0)),
        options=opts,
        start_time_s=0.5,
    )
    cube = sim.frame(0)[0]
    rf = np.fft.fft(cube * np.hanning(CFG.num_samples), axis=2)
    win = np.hanning(CFG.num_chirps)[:, None, None]
    rd = np.abs(np.fft.fftshift(np.fft.fft(rf[:, :4] * win, axis=0), axes=0)).sum(
        axis=1
    )  # (doppler, range)
    direct_bin, ghost_bin = round(d / DR), round(2 * d / DR)
    prof = rd.max(axis=0)
    assert abs(int(np.argmax(prof)) - direct_bin) <= 1
    ghost_region = prof[ghost_bin - 2 : ghost_bin + 3]
    assert ghost_region.max() > 100 * np.median(prof[100:200])  # a clear ghost above the sidelobes
    kd_direct = int(np.argmax(rd[:, direct_bin]))
    kd_ghost = int(np.argmax(rd[:, ghost_bin - 2 + int(np.argmax(ghost_region))]))
    assert abs((kd_direct - 64) - round(-v / DV)) <= 1
    assert abs((kd_ghost - 64) - round(-2 * v / DV)) <= 1


def test_propellers_spread_energy_over_doppler_near_range_zero():
    scene = Scene("empty", 5, [], [], RadarMount())
    base = dict(thermal_noise=True, leakage=False, quantize=False)
    on = FrameSimulator(
        CFG,
        scene,
        _static_trajectory(),
        options=SimOptions(propellers=True, **base),
        start_time_s=0.5,
    )
    off = FrameSimulator(
        CFG,
        scene,
        _static_trajectory(),
        options=SimOptions(propellers=False, **base),
        start_time_s=0.5,
    )

    def occupied_doppler_bins(cube):
        rf = np.fft.fft(cube * np.hanning(CFG.num_samples), axis=2)
        rd = (
            np.abs(np.fft.fft(rf[:, :4, :6] * np.hanning(CFG.num_chirps)[:, None, None], axis=0))
            ** 2
        )
        rd = rd.mean(axis=1)  # (doppler, first 6 range bins)
        noise = (
            np.median(np.abs(np.fft.fft(rf[:, :4, 100:140], axis=0)) ** 2) * 0.375
        )  # Hann power loss
        return int((rd.max(axis=1) > 10 * noise).sum())

    assert occupied_doppler_bins(on.frame(0)[0]) > 40  # micro-Doppler smeared across the spectrum
    assert occupied_doppler_bins(off.frame(0)[0]) < 3


def test_leakage_and_dc_sit_at_range_zero_and_zero_doppler():
    scene = Scene("empty", 6, [], [], RadarMount())
    opts = SimOptions(thermal_noise=True, propellers=False, leakage=True)
    cube = FrameSimulator(CFG, scene, _static_trajectory(), options=opts, start_time_s=0.5).frame(
        0
    )[0]
    x = cube[..., 0].astype(float) + 1j * cube[..., 1]
    rf = np.fft.fft(x, axis=2)
    rd = np.abs(np.fft.fftshift(np.fft.fft(rf, axis=0), axes=0)).mean(axis=1)
    k_d, k_r = np.unravel_index(np.argmax(rd), rd.shape)
    assert k_d == 64 and k_r <= 1


def test_quantization_clips_instead_of_wrapping():
    cube = point_cube(0.5, 0.0, 0.0, amp=50_000.0)
    iq, clipped = quantize_iq(cube)
    assert clipped > 0 and iq.dtype == np.int16
    assert iq.max() == 32767 and iq.min() == -32768
    # no wrap-around: where the true value exceeded full scale the stored one sits at the rail
    over = cube.real > 32767
    assert np.all(iq[..., 0][over] == 32767)


def test_same_seed_same_bytes_other_seed_other_bytes():
    from radar_repr_ros.sim.scenarios import build_scenario

    frames = []
    for seed in (11, 11, 12):
        setup = build_scenario("target", 2, seed, CFG)
        sim = FrameSimulator(
            CFG, setup.scene, setup.trajectory, start_time_s=setup.first_frame_time_s
        )
        frames.append(sim.frame(1)[0].tobytes())
    assert frames[0] == frames[1]
    assert frames[0] != frames[2]


def test_beat_frequency_formula_matches_the_config():
    # exp(2j pi f n / fs) of a static target at R has f = 2 S R / c
    r = 3.3
    cube = point_cube(r, 0.0, 0.0)
    phase = np.unwrap(np.angle(cube[0, 0]))
    f = np.polyfit(np.arange(CFG.num_samples) / CFG.sample_rate_hz, phase, 1)[0] / (2 * np.pi)
    assert f == pytest.approx(2 * CFG.slope_hz_per_s * r / SPEED_OF_LIGHT, rel=1e-6)


@pytest.mark.parametrize("v", [-1.5, 0.5, 3.0])
def test_doppler_scale_is_exact(v):
    """Noise-free: the chirp-to-chirp phase of a point target at its range bin advances by
    4 pi v T_tx / lambda with the config's lambda (the centre of the sampled sweep), so
    measured / true radial velocity is 1 within 0.1 % (it was 0.98695 with the phase taken at
    the ADC start frequency, 77.55 GHz)."""
    cfg = CFG.replace(if_highpass_hz=0.0)
    t = np.arange(0, 2, 0.01)
    traj = Trajectory(
        t,
        np.array([0.0, 0, 1.0])[None] + t[:, None] * np.array([v, 0, 0])[None],
        np.zeros((len(t), 3)),
    )
    scene = Scene(
        "one",
        1,
        [],
        [PointScatterer("p", "clutter", [6.0, 0, 1.0], 1.0)],
        RadarMount(translation=[0, 0, 0]),
    )
    cube = FrameSimulator(cfg, scene, traj, options=NOTHING, start_time_s=0.5).frame(0)[0]
    rf = np.fft.fft(cube, axis=2)
    k = int(np.argmax(np.abs(rf).sum(axis=(0, 1))))
    slope = np.polyfit(np.arange(cfg.num_chirps), np.unwrap(np.angle(rf[:, 0, k])), 1)[0]
    measured = slope * cfg.wavelength_m / (4 * math.pi * cfg.same_tx_period_s)
    assert measured / (-v) == pytest.approx(1.0, abs=1e-3)  # moving towards +x: range decreases


@pytest.mark.parametrize("num_samples", [2, 4, 6])
def test_gridded_synthesis_of_a_few_samples_per_chirp_matches_the_exact_one(num_samples):
    """Issue 34 row 21: with 2 samples the NUFFT grid (2 x 2 points) is shorter than its kernel
    (8 points), so the padded columns wrap more than once; folding them back only once raised
    "operands could not be broadcast" for any valid config this small (1 x 1 antennas too)."""
    from radar_repr_ros.sim.generate import scenario_simulator

    cfg = RadarConfig(num_chirps=2, num_tx=1, num_rx=1, num_samples=num_samples)
    cubes = {}
    for synthesis in ("exact", "gridded"):
        opts = SimOptions(synthesis=synthesis, quantize=False)
        _setup, sim, _ = scenario_simulator("wall", 3, 2, cfg, options=opts)
        cubes[synthesis] = sim.frame(1)[0]
    assert cubes["gridded"].shape == (2, 1, num_samples)
    scale = np.abs(cubes["exact"]).max()
    assert scale > 10  # the wall's echo, well above the noise
    np.testing.assert_allclose(cubes["gridded"], cubes["exact"], atol=0.05 + 1e-5 * scale)


def test_gridded_synthesis_matches_the_exact_gemm_to_quantization_level():
    """The default gridded (NUFFT) synthesis against the dense exact one, same frame of the lab
    wall scene: at most 0.05 counts apart before quantization (noise std 9.2), so at most 1 LSB
    after it, on well under 1 % of the values."""
    import dataclasses

    from radar_repr_ros.sim.generate import scenario_simulator

    cubes = {}
    for synthesis in ("exact", "gridded"):
        for quantize in (False, True):
            opts = SimOptions(synthesis=synthesis, quantize=quantize)
            _setup, sim, _ = scenario_simulator("wall", 3, 2, CFG, options=opts)
            cubes[synthesis, quantize] = sim.frame(2)[0]
    diff = np.abs(cubes["exact", False] - cubes["gridded", False])
    assert diff.max() < 0.05 and np.abs(cubes["exact", False]).max() > 100
    q = np.abs(cubes["exact", True].astype(int) - cubes["gridded", True].astype(int))
    assert q.max() <= 1 and np.mean(q > 0) < 0.01
    with pytest.raises(ValueError, match="unknown synthesis"):
        synthesize_cube(
            CFG,
            FrameScatterers(np.ones(1, complex), np.ones((1, 128, 2)), np.zeros(1)),
            None,
            dataclasses.replace(NOTHING, synthesis="fast"),
        )
