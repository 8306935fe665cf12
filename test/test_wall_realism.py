"""Wall realism (docs/wall_realism.md): how the simulator's wall echo depends on the incidence
angle, against numbers derived by hand, and the default ``lab`` bytes pinned.

The scene is the lab room's end wall alone (painted plaster, 8 m x 3.2 m, at x = 5 m), the radar
hovering in front of it; every check reads a plain range FFT written here (rectangular window,
power averaged over chirps and channels), not the package's DSP.
"""

import hashlib
import importlib.util
import json
import math
from pathlib import Path

import numpy as np
import pytest

from radar_repr_ros.config import RadarConfig
from radar_repr_ros.sim.realism import realism_profile
from radar_repr_ros.sim.scene import Plane, RadarMount, Scene
from radar_repr_ros.sim.synth import FrameSimulator, SimOptions
from radar_repr_ros.sim.trajectory import Trajectory

CFG = RadarConfig()
DR = CFG.range_resolution_m
N = CFG.num_samples
LAM = CFG.wavelength_m
MOUNT_X, MOUNT_Z = 0.12, -0.04  # radar_link in base_link (RadarMount's default)
WALL_X, WALL_HALF_Y, WALL_H, HOVER_Z = 5.0, 4.0, 3.2, 1.4
# element pattern G0 cos(az)^qa cos(el)^qe, -3 dB at half the 60 x 28 deg beamwidths
G0 = 10 ** (9.0 / 10)
QA = math.log(0.5) / math.log(math.cos(math.radians(30.0)))  # 4.82
QE = math.log(0.5) / math.log(math.cos(math.radians(14.0)))  # 22.5
# radar equation in counts^2: A^2 = K sigma G^2 / R^4 (Pt 12 dBm, full scale -20 dBm)
K_COUNTS = 32767.0**2 * 10**1.2 * LAM**2 / ((4 * math.pi) ** 3 * 10**-2.0)
# thermal noise per complex sample: k T0 fs F = -173.98 dBm/Hz + 10 log10(6.24 MHz) + 15 dB
NOISE_VAR = 32767.0**2 * 10 ** ((-173.98 + 10 * math.log10(6.24e6) + 15.0 + 20.0) / 10)
# plaster (sim.scene.MATERIALS): sigma0 = 0.08 cos(theta)^1.5, mirror 0.45 x Rayleigh factor
SIGMA0, DIFFUSE_EXP = 0.08, 1.5
GAMMA = 0.45 * math.exp(-0.5 * (4 * math.pi * 0.6e-3 / LAM) ** 2)

QUIET = dict(leakage=False, propellers=False, multipath=False, quantize=False)


def _wall_scene(seed=11):
    wall = Plane(
        "wall_x_pos",
        "wall",
        [WALL_X, 0, WALL_H / 2],
        [-1, 0, 0],
        [0, 1, 0],
        [WALL_HALF_Y, WALL_H / 2],
        "plaster",
    )
    return Scene("one_wall", seed, [wall], [], RadarMount(), task_walls=["wall_x_pos"])


def _frame(d, yaw_deg, realism="ideal", config=CFG, **options):
    """One frame (complex (C, V, S)) with the radar hovering at perpendicular distance ``d`` from
    the wall, yawed by ``yaw_deg`` (positive = left)."""
    t = np.arange(0, 2.0, 0.01)
    yaw = math.radians(yaw_deg)
    # base_link placed so that the radar origin (0.12 m ahead of it) is at (5 - d, 0, 1.36)
    x, y = WALL_X - d - MOUNT_X * math.cos(yaw), -MOUNT_X * math.sin(yaw)
    traj = Trajectory(
        t,
        np.column_stack([np.full_like(t, x), np.full_like(t, y), np.full_like(t, HOVER_Z)]),
        np.column_stack([np.zeros_like(t), np.zeros_like(t), np.full_like(t, yaw)]),
    )
    sim = FrameSimulator(
        config,
        _wall_scene(),
        traj,
        options=SimOptions(**options),
        start_time_s=0.5,
        realism=realism,
    )
    out = sim.frame(0)[0]
    if out.ndim == 4:  # quantized int16 I/Q
        out = out[..., 0].astype(np.float64) + 1j * out[..., 1]
    return out


def _range_power(cube, hann=False):
    """Mean |range FFT|^2 per bin over chirps and channels (rectangular window, or a periodic
    Hann window whose sidelobes keep the strong near-range leakage out of the far bins)."""
    w = 0.5 - 0.5 * np.cos(2 * np.pi * np.arange(N) / N) if hann else np.ones(N)
    return (np.abs(np.fft.fft(cube * w, axis=2)) ** 2).mean(axis=(0, 1))


def _bin_of(r_m, realism):
    return round((r_m + realism_profile(realism).range_bias_m) / DR)


@pytest.mark.parametrize("realism", ["ideal", "lab"])
def test_square_wall_lands_in_bin_round_d_over_dr(realism):
    """Facing the wall squarely at d (every effect on: noise, leakage, propellers, diffuse,
    mirror, ghost) the strongest range bin beyond 1 m (Hann window) is round((d + range bias) /
    dr): the mirror return of the foot of the perpendicular stands above the diffuse spread; the
    package's classical estimator (Capon RA peak) agrees to a bin."""
    from radar_repr_ros.dsp import range_azimuth_map
    from radar_repr_ros.tasks.baselines import wall_distance

    bias = realism_profile(realism).range_bias_m
    d = 110 * DR - bias  # the (biased) range sits on bin 110
    cube = _frame(d, 0.0, realism)
    p = _range_power(cube, hann=True)
    lo, hi = round(1.0 / DR), round(17.0 / DR)
    assert lo + int(np.argmax(p[lo:hi])) == _bin_of(d, realism) == 110
    est = float(wall_distance(range_azimuth_map(cube.astype(np.complex64), CFG), CFG))
    assert abs(est - 110 * DR) <= DR + 1e-9


def test_yawed_wall_keeps_its_mirror_return_at_the_foot_of_the_perpendicular():
    """A wall much larger than its first Fresnel zone (sqrt(lambda d) = 0.18 m at 8 m) does not
    lose its mirror return when the radar is yawed: the return comes from the foot of the
    perpendicular, at range d and azimuth -yaw, with the image-theory RCS pi Gamma^2 d^2, and only
    the two-way element gain at the yaw angle changes it: cos(25 deg)^(2 qa) = -4.1 dB."""
    cfg = CFG.replace(if_highpass_hz=0.0)
    d = 110 * DR
    k = 110
    opts = dict(QUIET, thermal_noise=False, diffuse=False)
    p0 = _range_power(_frame(d, 0.0, "ideal", cfg, **opts))
    cube25 = _frame(d, 25.0, "ideal", cfg, **opts)
    p25 = _range_power(cube25)
    assert int(np.argmax(p0)) == k and int(np.argmax(p25)) == k
    sigma = math.pi * GAMMA**2 * d**2
    a0 = math.sqrt(K_COUNTS * sigma * G0**2 / d**4)
    assert p0[k] == pytest.approx((N * a0) ** 2, rel=0.02)
    loss_db = 10 * math.log10(p25[k] / p0[k])
    assert loss_db == pytest.approx(2 * QA * 10 * math.log10(math.cos(math.radians(25))), abs=0.1)
    # its azimuth: Bartlett scan of bin k over the 8 virtual channels (hovering: no TX Doppler)
    x = np.fft.fft(cube25, axis=2)[:, :, k]
    theta = np.radians(np.arange(-60.0, 60.01, 0.1))
    steer = np.exp(-1j * np.pi * np.arange(CFG.num_virtual)[:, None] * np.sin(theta)[None])
    az = math.degrees(theta[int(np.argmax((np.abs(x @ steer.conj()) ** 2).sum(axis=0)))])
    assert az == pytest.approx(-25.0, abs=1.0)


def _predicted_diffuse_snr_db(d, yaw_deg, r_lo, r_hi, step=0.01):
    """Mean diffuse power per range bin of the wall strip r_lo <= r < r_hi over the noise power
    per bin, dB: N sum(A^2) / (bins x noise variance), A^2 = K sigma0 cos^1.5(inc) G^2 / R^4 dA
    integrated on a ``step`` grid over the wall (the simulator uses jittered 0.3 m patches)."""
    y = np.arange(-WALL_HALF_Y + step / 2, WALL_HALF_Y, step)
    z = np.arange(step / 2, WALL_H, step) - (HOVER_Z + MOUNT_Z)
    yy, zz = np.meshgrid(y, z, indexing="ij")
    r = np.sqrt(d * d + yy * yy + zz * zz)
    ux, uy = d / r, yy / r  # towards the wall point, mocap axes (z enters through r)
    c, s = math.cos(math.radians(yaw_deg)), math.sin(math.radians(yaw_deg))
    xr, yr = c * ux + s * uy, -s * ux + c * uy  # in radar_link
    horiz = np.hypot(xr, yr)
    gain = G0 * np.maximum(np.where(xr > 0, (xr / horiz) ** QA * horiz**QE, 0.0), 1e-3)
    a2 = K_COUNTS * SIGMA0 * ux**DIFFUSE_EXP * gain**2 / r**4 * step * step
    band = (r >= r_lo) & (r < r_hi)
    per_bin = a2[band].sum() / ((r_hi - r_lo) / DR)
    return 10 * math.log10(N * per_bin / NOISE_VAR)


@pytest.mark.parametrize("realism", ["ideal", "lab"])
def test_yawed_wall_diffuse_return_along_the_boresight_stands_above_the_noise(realism):
    """The plaster wall's diffuse backscatter (sigma0 = -11 dB x cos^1.5) is there at oblique
    incidence: 8 m from the wall, yawed 25 deg, with the mirror return switched off, the range
    bins around the boresight range d / cos(25 deg) = 8.83 m stand 10 dB (derived here) above
    the thermal noise per bin, before any Doppler or angle integration; measured within 3 dB."""
    d, yaw = 8.0, 25.0
    p = _range_power(_frame(d, yaw, realism, thermal_noise=True, specular=False, **QUIET))
    noise = float(np.median(p[round(1.5 / DR) : round(6.5 / DR)]))  # nothing closer than 8 m
    assert noise == pytest.approx(N * NOISE_VAR, rel=0.1)
    rb = d / math.cos(math.radians(yaw))
    kb = _bin_of(rb, realism)
    measured_db = 10 * math.log10(float(np.mean(p[kb - 5 : kb + 6])) / noise)
    predicted_db = _predicted_diffuse_snr_db(d, yaw, (kb - 5.5) * DR, (kb + 5.5) * DR)
    assert predicted_db >= 8.0
    assert measured_db == pytest.approx(predicted_db, abs=3.0)


# SHA-256 of the ADC frames (stamp + int16 bytes) of `simulate_bag("wall", 2, 500, ...)` with
# the defaults (realism "lab"), recorded before the wall-realism work on numpy 2.4.6 with
# OpenBLAS's SkylakeX kernels; the bytes are fixed per numpy build and kernel family.
GOLDEN_WALL_500 = "88ce1a3a9bd0f04cdb0e1d13aea8880052568836a9dcbe4cc350afb6e6b26a02"
GOLDEN_PLATFORM = ("2.4.6", "SkylakeX")


def _adc_sha256(path):
    from radar_repr_ros.bag.reader import RadarBagReader

    h = hashlib.sha256()
    frames = []
    with RadarBagReader(path) as reader:
        for stamp, iq in reader.iter_frames(complex_=False):
            h.update(str(stamp).encode())
            h.update(iq.tobytes())
            frames.append(np.array(iq))
    return h.hexdigest(), frames


def _load_script():
    path = Path(__file__).resolve().parents[1] / "scripts" / "wall_realism.py"
    spec = importlib.util.spec_from_file_location("wall_realism_script", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_default_lab_bag_is_bit_identical_and_untouched_by_the_counterfactual_arms(tmp_path):
    """The default simulator output stays bit-identical: a 2-frame lab wall bag of seed 500
    against the digest recorded before this work (where numpy and its BLAS kernels match), and
    against itself after the script's counterfactual simulators (concrete walls, no diffuse, no
    side clutter) were built and run in the same process; the bag's frames are exactly
    ``FrameSimulator.frame`` of ``scenario_simulator``, which the no-side-clutter arm relies on."""
    import dataclasses

    from threadpoolctl import threadpool_info

    from radar_repr_ros.sim.generate import scenario_simulator, simulate_bag
    from radar_repr_ros.sim.realism import LAB

    simulate_bag("wall", 2, 500, tmp_path / "before")
    before, frames = _adc_sha256(tmp_path / "before")

    script = _load_script()
    concrete = dataclasses.replace(LAB, name="lab_concrete_walls", wall_material="concrete")
    for realism, opts in ((concrete, SimOptions()), ("lab", SimOptions(diffuse=False))):
        scenario_simulator("wall", 2, 500, options=opts, realism=realism)[1].frame(0)
    _setup, sim, _ = scenario_simulator("wall", 2, 500)
    for k, iq in enumerate(frames):
        assert np.array_equal(sim.frame(k)[0], iq)
    script.without_side_clutter(sim)
    assert not np.array_equal(sim.frame(0)[0], frames[0])

    simulate_bag("wall", 2, 500, tmp_path / "after")
    after, _ = _adc_sha256(tmp_path / "after")
    assert after == before
    archs = {i.get("architecture") for i in threadpool_info() if i.get("user_api") == "blas"}
    if np.__version__ != GOLDEN_PLATFORM[0] or archs != {GOLDEN_PLATFORM[1]}:
        pytest.skip(f"golden digest is for numpy {GOLDEN_PLATFORM[0]} / {GOLDEN_PLATFORM[1]}")
    assert before == GOLDEN_WALL_500


@pytest.mark.parametrize(
    "argv, words",
    [
        (["--bags", "0"], "--bags must be in 1..50"),
        (["--frames", "2"], "--frames must be in 3..600"),
        (["--first-seed", "300"], "overlap the reserved seeds 100-499"),
        (["--first-seed", "1"], "overlap the reserved seeds 1-3"),
        (["--arms", "lab,lab_diffuse"], "unknown arm(s) lab_diffuse"),
    ],
)
def test_script_refuses_bad_arguments_in_one_line(argv, words, capsys):
    script = _load_script()
    with pytest.raises(SystemExit) as exc:
        script.main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and words in err


@pytest.mark.slow
def test_script_tiny_run_writes_its_figure_and_tables(tmp_path, capsys):
    """One seed, 4 frames, lab only: a progress line per bag and arm, the per-frame table with
    each frame's peak source, the PNG and the markdown (about 4-7 s: marked slow)."""
    script = _load_script()
    out = tmp_path / "out"
    assert script.main(["--bags", "1", "--frames", "4", "--arms", "lab", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "[1/1] seed 500" in printed and "seed 500 lab" in printed
    data = json.loads((out / "wall_realism.json").read_text())
    rows = data["frames_table"]
    assert rows and all(r["arm"] == "lab" and "peak_source" in r for r in rows)
    assert (out / "wall_realism.png").stat().st_size > 10_000
    assert "| abs(yaw) deg |" in (out / "wall_realism.md").read_text()
