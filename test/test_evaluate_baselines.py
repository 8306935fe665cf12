"""The paper's classical baselines on simulated scenarios: right most of the time, and with the
paper's failure modes (clutter / multipath outliers, range over-estimate under yaw)."""

import math

import numpy as np
import pytest

from radar_repr_ros.cli.main import main
from radar_repr_ros.config import RadarConfig
from radar_repr_ros.dsp import range_azimuth_map
from radar_repr_ros.sim.scene import Plane, RadarMount, Scene
from radar_repr_ros.sim.synth import FrameSimulator
from radar_repr_ros.sim.trajectory import Trajectory
from radar_repr_ros.tasks.baselines import wall_distance
from radar_repr_ros.tasks.evaluate import evaluate_bag

CFG = RadarConfig()
TWO_RANGE_CELLS = 2 * CFG.range_resolution_m
TWO_DOPPLER_CELLS = 2 * CFG.velocity_resolution_mps
TWO_ANGLE_CELLS = 2 * math.pi / CFG.num_angle_bins


@pytest.fixture(scope="module")
def bags(tmp_path_factory):
    root = tmp_path_factory.mktemp("eval")
    paths = {}
    for scenario, frames, seed in (("wall", 40, 2), ("target", 40, 3)):
        paths[scenario] = root / scenario
        assert (
            main(
                [
                    "simulate",
                    "--scenario",
                    scenario,
                    "--frames",
                    str(frames),
                    "--seed",
                    str(seed),
                    "--out",
                    str(paths[scenario]),
                    "--realism",
                    "ideal",
                    "--quiet",
                ]
            )
            == 0
        )
    return paths


def _errors(ev, task):
    m = ev.valid[task]
    return (ev.estimates["radar"][task] - ev.truth[task])[m]


def test_wall_scenario_baselines(bags):
    ev = evaluate_bag(bags["wall"])
    assert ev.tasks == ["distance", "velocity"]
    dist, vel = _errors(ev, "distance"), _errors(ev, "velocity")
    assert (
        len(dist) >= 38 and len(vel) >= 36
    )  # the first and last frame have no central difference
    # right on most frames ...
    assert np.mean(np.abs(dist) <= TWO_RANGE_CELLS) > 0.5
    assert np.mean(np.abs(vel) <= TWO_DOPPLER_CELLS) > 0.7
    # ... with outliers from clutter and multipath that blow up the RMSE
    assert np.any(np.abs(dist) > 0.5)
    assert np.sqrt(np.mean(dist**2)) > 3 * (np.percentile(dist, 75) - np.percentile(dist, 25))


def test_target_scenario_baselines(bags):
    ev = evaluate_bag(bags["target"])
    assert ev.tasks == ["target_distance", "target_angle"]
    assert np.mean(np.abs(_errors(ev, "target_distance")) <= TWO_RANGE_CELLS) > 0.7
    assert np.mean(np.abs(_errors(ev, "target_angle")) <= TWO_ANGLE_CELLS) > 0.7


@pytest.mark.compile
def test_evaluate_cli_writes_table_and_plots(bags, tmp_path, capsys):
    out = tmp_path / "report"
    assert (
        main(["evaluate", str(bags["wall"]), str(bags["target"]), "--out", str(out), "--quiet"])
        == 0
    )
    text = capsys.readouterr().out
    assert "Distance (i)" in text and "Target Angle (iv)" in text and "radar" in text
    assert (out / "table2.md").read_text().count("|") > 10
    pngs = sorted(p.name for p in out.glob("*.png"))
    assert len(pngs) == 12 and all((out / p).stat().st_size > 5000 for p in pngs)


def test_bad_bag_gives_one_line(tmp_path, capsys):
    rc = main(["evaluate", str(tmp_path / "missing")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and err[0].startswith("radar-repr: error:")


def _hover_trajectory(radar_xy, yaw):
    t = np.arange(0, 2.0, 0.01)
    mount = RadarMount()
    base = np.array([radar_xy[0], radar_xy[1], 1.4]) - mount.translation[0] * np.array(
        [math.cos(yaw), math.sin(yaw), 0]
    )
    return Trajectory(
        t,
        np.repeat(base[None], len(t), 0),
        np.column_stack([np.zeros_like(t), np.zeros_like(t), np.full_like(t, yaw)]),
    )


def test_range_over_estimate_grows_with_yaw():
    """A plaster wall 5 m ahead, 8 independent scenes (speckle) per yaw.  Facing it squarely the
    highest RA peak is the specular foot at 5 m; yawed by 35 deg the foot is 35 deg off the main
    lobe and on a share of the scenes the diffuse wall nearer the boresight wins, so the baseline
    over-estimates (at most up to the boresight range 5 / cos 35 = 6.10 m), as the paper
    reports."""
    wall = Plane("wall", "wall", [5.0, 0, 1.6], [-1, 0, 0], [0, 1, 0], [6, 1.6], "plaster")
    errs = {}
    for yaw_deg in (0, 35):
        errs[yaw_deg] = []
        for seed in range(20, 28):
            scene = Scene("wall_only", seed, [wall], [], RadarMount())
            sim = FrameSimulator(
                CFG, scene, _hover_trajectory((0.0, 0.0), math.radians(yaw_deg)), start_time_s=0.5
            )
            iq = sim.frame(0)[0]
            cube = iq[..., 0].astype(np.float32) + 1j * iq[..., 1].astype(np.float32)
            errs[yaw_deg].append(float(wall_distance(range_azimuth_map(cube, CFG), CFG)) - 5.0)
    square, yawed = np.array(errs[0]), np.array(errs[35])
    assert np.all(np.abs(square) <= TWO_RANGE_CELLS)
    over = (yawed > 0.3) & (yawed <= 5.0 / math.cos(math.radians(35)) - 5.0 + TWO_RANGE_CELLS)
    assert over.sum() >= 3
    assert np.median(yawed) >= np.median(square)
