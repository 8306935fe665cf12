"""The DSP on the simulator's own scenes (walls, clutter, leakage, propellers, noise, int16):
Capon against OpenRadar, and CFAR finding planted targets inside a cluttered room."""

import math

import numpy as np
import pytest
from helpers.openradar import OPENRADAR_MATRIX

from radar_repr_ros.config import RadarConfig
from radar_repr_ros.dsp import range_azimuth_map, range_fft
from radar_repr_ros.dsp.cfar import detect
from radar_repr_ros.sim.scenarios import build_scenario
from radar_repr_ros.sim.scene import PointScatterer, RadarMount, Scene
from radar_repr_ros.sim.synth import FrameSimulator
from radar_repr_ros.sim.trajectory import Trajectory

CFG = RadarConfig()


def _complex(iq):
    return iq[..., 0].astype(np.float32) + 1j * iq[..., 1].astype(np.float32)


def _scenario_frame(name, seed, k=3):
    setup = build_scenario(name, k + 1, seed, CFG)
    sim = FrameSimulator(CFG, setup.scene, setup.trajectory, start_time_s=setup.first_frame_time_s)
    return _complex(sim.frame(k)[0])


@OPENRADAR_MATRIX
@pytest.mark.parametrize("scenario", ["aisles", "wall", "target"])
def test_capon_matches_openradar_on_simulated_scenes(openradar, scenario):  # noqa: F811
    cube = _scenario_frame(scenario, seed=4)
    ours = range_azimuth_map(cube, CFG, forward_backward=True, diagonal_loading=0.0)
    ref = openradar(range_fft(cube, CFG))
    rel = np.abs(ours - ref) / np.abs(ref)
    assert rel.max() < 1e-3, f"{scenario}: max relative error {rel.max():.2e}"
    # the same peak angle in every range bin; where the argmaxes differ, the reference itself
    # must rate both angles equal to float rounding (a near-tie that thread scheduling can flip)
    ours_peak, ref_peak = np.argmax(ours, axis=1), np.argmax(ref, axis=1)
    rows = np.flatnonzero(ours_peak != ref_peak)
    tie = ref[rows, ours_peak[rows]] >= ref[rows, ref_peak[rows]] * (1 - 1e-5)
    assert np.all(tie), f"{scenario}: peak angle differs in range bins {rows[~tie].tolist()}"
    assert len(rows) <= 2


def test_cfar_finds_planted_targets_in_a_cluttered_room():
    """Three reflectors planted at known (range, azimuth) in the wall scene, seen by a drone
    flying at 1 m/s along +x: each is detected at its range bin, at the Doppler bin of
    -v cos(azimuth) and at its azimuth."""
    setup = build_scenario("wall", 5, 6, CFG)
    mount = RadarMount()
    t = np.arange(0, 3, 0.01)
    start = np.array([-2.0, 0.0, 1.4])
    traj = Trajectory(t, start + np.outer(t, [1.0, 0, 0]), np.zeros((len(t), 3)))
    t_mid = 0.5 + CFG.active_frame_time_s / 2
    radar_mid = start + np.array([t_mid, 0, 0]) + mount.translation
    planted = [(1.8, 20.0), (3.1, -35.0), (4.4, 5.0)]  # (range m, azimuth deg)
    points = list(setup.scene.points)
    for i, (r, az) in enumerate(planted):
        p = radar_mid + r * np.array([math.cos(math.radians(az)), math.sin(math.radians(az)), 0.0])
        points.append(PointScatterer(f"planted{i}", "clutter", p, 1.0))
    scene = Scene("planted", 6, setup.scene.planes, points, mount)
    cube = _complex(FrameSimulator(CFG, scene, traj, start_time_s=0.5).frame(0)[0])
    for method in ("ca", "os"):
        det = detect(cube, CFG, method=method, pfa=1e-4, doppler_compensation=True)
        for r, az in planted:
            k = round(r / CFG.range_resolution_m)
            d = CFG.num_chirps // 2 + round(
                -math.cos(math.radians(az)) / CFG.velocity_resolution_mps
            )
            hit = det[(abs(det["range_bin"] - k) <= 1) & (abs(det["doppler_bin"] - d) <= 1)]
            assert hit.size >= 1, (method, r, az)
            best = hit[np.argmax(hit["snr_db"])]
            assert abs(best["angle_rad"] - math.radians(az)) < math.radians(6), (
                method,
                r,
                az,
                best,
            )
