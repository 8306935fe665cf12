"""Simulate one scenario into a rosbag2 MCAP bag: ADC frames at 5 Hz, MOCAP at ~100 Hz.

Pure core (no rclpy): used by ``radar-repr simulate`` and by the demo.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from radar_repr_ros.config import RadarConfig
from radar_repr_ros.sim.scenarios import build_scenario
from radar_repr_ros.sim.scene import euler_to_quat
from radar_repr_ros.sim.synth import FrameSimulator, SimOptions

# Version of the simulated physics: bump it whenever a change alters the synthesized ADC, so that
# cached bags (the demo's) made by an older simulator are recognized and made again.
SIM_MODEL_VERSION = (
    5  # 4: Doppler at the sampled-sweep centre, numpy-only, realism; 5: gridded (NUFFT) synthesis
)

# Bags carry sim time from this epoch (2023-11-14T22:13:20Z) so that stamps look like wall time.
EPOCH_NS = 1_700_000_000 * 1_000_000_000
MOCAP_RATE_HZ = 100.0
MOCAP_POSITION_NOISE_M = 1e-3
MOCAP_ANGLE_NOISE_RAD = math.radians(0.1)


@dataclass
class SimulationSummary:
    path: str
    scenario: str
    frames: int
    poses: int
    clipped_values: int
    mean_scatterers_synthesized: float
    seconds: float

    @property
    def frames_per_second(self) -> float:
        return self.frames / self.seconds if self.seconds > 0 else float("inf")


def generator_recipe(
    scenario: str, num_frames: int, seed: int, realism: str = "lab", synthesis: str = "gridded"
) -> dict:
    """What made a simulated bag; stored in its scene JSON under ``generator``.

    ``synthesis`` names what decides the bytes: numpy's PCG64 streams and ziggurat normals, the
    gridded sum of tones (OpenBLAS sgemm + scipy's pocketfft, one thread); no torch, so neither
    torch nor the thread count changes them."""
    from radar_repr_ros import __version__
    from radar_repr_ros.sim.realism import realism_profile

    return {
        "tool": "radar-repr simulate",
        "package_version": __version__,
        "sim_model": SIM_MODEL_VERSION,
        "scenario": scenario,
        "frames": int(num_frames),
        "seed": int(seed),
        "realism": realism_profile(realism).name,
        "synthesis": f"{synthesis}; numpy PCG64 + ziggurat, OpenBLAS + pocketfft on 1 thread",
    }


def scenario_simulator(
    scenario: str,
    num_frames: int,
    seed: int,
    config: RadarConfig | None = None,
    options: SimOptions = SimOptions(),
    realism: str = "lab",
):
    """(ScenarioSetup, FrameSimulator, frame stamp errors (num_frames,) s) exactly as
    :func:`simulate_bag` makes them."""
    from radar_repr_ros.sim.realism import realism_profile

    config = config or RadarConfig()
    profile = realism_profile(realism)
    setup = build_scenario(scenario, num_frames, seed, config, realism=profile)
    sim = FrameSimulator(
        config,
        setup.scene,
        setup.trajectory,
        options=options,
        start_time_s=setup.first_frame_time_s,
        realism=profile,
        seed=seed,
    )
    return setup, sim, profile.stamp_offsets_s(num_frames, seed)


def mocap_samples(trajectory, t_start: float, t_end: float, rng: np.random.Generator):
    """MOCAP stream: times (N,), positions (N, 3) and quaternions (N, 4) with mm / 0.1 deg
    noise."""
    times = np.arange(t_start, t_end, 1.0 / MOCAP_RATE_HZ)
    pos = trajectory.position(times) + rng.normal(0, MOCAP_POSITION_NOISE_M, (len(times), 3))
    e = trajectory.euler_at(times) + rng.normal(0, MOCAP_ANGLE_NOISE_RAD, (len(times), 3))
    return times, pos, euler_to_quat(e[:, 0], e[:, 1], e[:, 2])


def simulate_bag(
    scenario: str,
    num_frames: int,
    seed: int,
    out: str | Path,
    *,
    config: RadarConfig | None = None,
    options: SimOptions = SimOptions(),
    overwrite: bool = False,
    realism: str = "lab",
    progress: Callable[[int], None] | None = None,
) -> SimulationSummary:
    """Simulate ``num_frames`` frames of ``scenario`` into the bag ``out`` (deterministic by seed).

    The bag is written to a temporary directory and renamed into place only when complete.
    ``realism``: "lab" (default; the documented real-world errors of ``sim.realism``) or
    "ideal"."""
    from radar_repr_ros.bag.writer import RadarBagWriter
    from radar_repr_ros.dsp.allocator import tune_malloc

    # a frame's ~50 MB of temporaries are otherwise fresh mmap pages every frame: ~6500 page
    # faults, a quarter of a frame's time (process-wide, harmless for a batch job)
    tune_malloc()
    config = config or RadarConfig()
    setup, sim, stamp_err_s = scenario_simulator(
        scenario, num_frames, seed, config, options, realism
    )
    rng = np.random.default_rng([seed, 99])
    last_frame_t = sim.frame_time_s(num_frames - 1)
    t_end = min(setup.trajectory.times_s[-1], last_frame_t + config.frame_period_s + 0.5)
    mocap_t, mocap_p, mocap_q = mocap_samples(setup.trajectory, 0.0, t_end, rng)
    mocap_ns = EPOCH_NS + np.round(mocap_t * 1e9).astype(np.int64)

    clipped = 0
    synthesized = 0
    started = time.perf_counter()
    written_poses = 0
    scene = setup.scene.to_dict()
    scene.update(setup.scene_extras)
    scene["generator"] = generator_recipe(scenario, num_frames, seed, realism, options.synthesis)
    with RadarBagWriter(
        out, config, scene, radar_mount=setup.scene.radar_mount.to_dict(), overwrite=overwrite
    ) as writer:
        for k in range(num_frames):
            # the logger stamps a frame when it arrives (latency + jitter of the lab profile)
            stamp_ns = EPOCH_NS + int(round((sim.frame_time_s(k) + stamp_err_s[k]) * 1e9))
            upto = int(np.searchsorted(mocap_ns, stamp_ns, side="right"))
            if upto > written_poses:
                writer.write_poses(
                    mocap_ns[written_poses:upto],
                    mocap_p[written_poses:upto],
                    mocap_q[written_poses:upto],
                )
                written_poses = upto
            iq, n_clip, stats = sim.frame(k)
            clipped += n_clip
            synthesized += stats["synthesized"]
            writer.write_frame(stamp_ns, iq)
            if progress is not None:
                progress(1)
        if written_poses < len(mocap_ns):
            writer.write_poses(
                mocap_ns[written_poses:], mocap_p[written_poses:], mocap_q[written_poses:]
            )
    seconds = time.perf_counter() - started
    return SimulationSummary(
        str(out),
        scenario,
        num_frames,
        len(mocap_ns),
        clipped,
        synthesized / max(num_frames, 1),
        seconds,
    )


__all__ = [
    "EPOCH_NS",
    "SIM_MODEL_VERSION",
    "SimulationSummary",
    "generator_recipe",
    "mocap_samples",
    "scenario_simulator",
    "simulate_bag",
]
