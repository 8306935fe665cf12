#!/usr/bin/env python3
"""Wall realism (issue 18, deliverable 5): classical wall-distance error against |yaw| on
simulated wall bags, and what the highest RA peak of each gross error is.

For every seed it simulates a ``wall`` bag with realism ``lab`` and evaluates the classical row
("radar": range of the highest gated Capon RA peak) with ``evaluate_bag``, then the same seed
under counterfactual arms that each change one thing:

* ``specular_only``: no diffuse scattering at all (``SimOptions(diffuse=False)``: walls, floor
  and ceiling keep only their coherent mirror return), the world the "a specular wall vanishes
  at oblique incidence" hypothesis assumes;
* ``diffuse_only``: concrete walls (``Realism.wall_material="concrete"``, 1.2 mm rms: Rayleigh
  factor 4e-4, so no mirror return; diffuse sigma0 -10 dB), i.e. walls that scatter like
  Lambertian-ish rough surfaces only;
* ``no_side_clutter``: the lab bag's own frames re-synthesized without the 20 furniture points
  along the side walls (same trajectory, noise and realism draws; nothing else changes);
* ``gate_0p5``: the lab bag evaluated with a 0.5 m instead of 0.3 m near-range gate (the
  drone's own propeller returns sit at <= 0.31 m + the lab's 0.04 m range bias, just past 0.3 m);
* ``no_side_clutter_gate_0p5``: both.

Each lab frame's peak is attributed to the scene element whose simulated scatterers put the most
power into the peak cell (+-1 range bin, +-8 deg), from the simulator's own scatterer list.

Writes ``wall_realism.png`` (error and gross-error share per |yaw| bin, all arms),
``wall_realism.json`` and ``wall_realism.md`` to ``--out`` and prints the tables.  Yaw is the
horizontal angle between the radar boresight and the normal of the end wall it faces (0 =
square).  Seeds 1-3 (demo) and 100-499 (training, head fitting, evaluation, pilot) are refused.

    .venv/bin/python scripts/wall_realism.py --bags 3 --frames 120 --out reports/wall_realism
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import tempfile
import time
from collections import Counter, defaultdict
from pathlib import Path

import numpy as np

ARMS = (
    "lab",
    "specular_only",
    "diffuse_only",
    "no_side_clutter",
    "gate_0p5",
    "no_side_clutter_gate_0p5",
)
ARM_LABELS = {
    "lab": "lab (plaster walls: mirror + diffuse)",
    "specular_only": "no diffuse scattering (mirror-only walls)",
    "diffuse_only": "concrete walls (diffuse only, no mirror)",
    "no_side_clutter": "lab without the side-wall furniture points",
    "gate_0p5": "lab, estimator gate 0.5 m (instead of 0.3 m)",
    "no_side_clutter_gate_0p5": "lab without furniture, gate 0.5 m",
}
YAW_EDGES = (0, 5, 10, 15, 20, 25, 30, 35, 40, 50, 90)
GROSS_M = 1.0  # |error| above this is a gross error
PEAK_CELL_BINS = 1  # attribution cell: +- this many range bins ...
PEAK_CELL_DEG = 8.0  # ... and +- this many degrees of azimuth around the RA peak
RESERVED_SEEDS = ((1, 3), (100, 499))


class _Parser(argparse.ArgumentParser):
    """argparse whose errors are one line on stderr (exit status 2)."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"wall_realism.py: error: {message}\n")


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    p = _Parser(description=__doc__.split("\n\n")[0])
    p.add_argument("--bags", type=int, default=3, help="number of seeds (default 3)")
    p.add_argument("--frames", type=int, default=120, help="frames per bag (default 120)")
    p.add_argument("--first-seed", type=int, default=500, help="first seed (default 500)")
    p.add_argument("--out", type=Path, default=Path("reports/wall_realism"))
    p.add_argument(
        "--arms",
        default=",".join(ARMS),
        help=f"comma-separated subset of {','.join(ARMS)} (lab is always run)",
    )
    p.add_argument("--work", type=Path, default=None, help="keep the bags here (default: temp)")
    args = p.parse_args(argv)
    if not 1 <= args.bags <= 50:
        p.error(f"--bags must be in 1..50, got {args.bags}")
    if not 3 <= args.frames <= 600:
        p.error(f"--frames must be in 3..600, got {args.frames}")
    seeds = range(args.first_seed, args.first_seed + args.bags)
    for lo, hi in RESERVED_SEEDS:
        if seeds.start <= hi and seeds.stop - 1 >= lo:
            p.error(
                f"seeds {seeds.start}-{seeds.stop - 1} overlap the reserved seeds {lo}-{hi}"
                " (1-3: demo; 100-499: training, head fitting, evaluation, pilot); use >= 500"
            )
    if args.first_seed < 0:
        p.error(f"--first-seed must be >= 0, got {args.first_seed}")
    arms = [a.strip() for a in args.arms.split(",") if a.strip()]
    bad = [a for a in arms if a not in ARMS]
    if bad:
        p.error(f"unknown arm(s) {', '.join(bad)}; choose from {', '.join(ARMS)}")
    args.arms = ["lab"] + [a for a in ARMS if a in arms and a != "lab"]
    if args.out.exists() and not args.out.is_dir():
        p.error(f"--out {args.out} exists and is not a directory")
    args.seeds = list(seeds)
    return args


# --- geometry ------------------------------------------------------------------------------


def wall_yaw_deg(gt: dict, scene: dict) -> np.ndarray:
    """Signed horizontal angle (deg) between the boresight and the inward normal's opposite of
    the end wall the radar faces, per frame (NaN where there is none); 0 = square to it."""
    normals = {p["name"]: np.asarray(p["normal"], float) for p in scene["planes"]}
    bore = gt["radar_rotation"][:, :, 0]
    out = np.full(len(bore), np.nan)
    for i, w in enumerate(gt["wall_index"]):
        if w < 0:
            continue
        facing = -normals[gt["wall_names"][w]]
        b = bore[i]
        out[i] = math.degrees(
            math.atan2(facing[0] * b[1] - facing[1] * b[0], facing[0] * b[0] + facing[1] * b[1])
        )
    return out


def bag_ground_truth(path: Path) -> tuple[dict, dict, object]:
    """(ground truth dict at the frame header stamps, scene dict, config) of a bag."""
    from radar_repr_ros.bag.reader import RadarBagReader
    from radar_repr_ros.tasks.ground_truth import ground_truth

    with RadarBagReader(path) as reader:
        pose_ns, pos, quat = reader.read_poses()
        scene, cfg = reader.scene, reader.config
        stamps = np.array([s for s, _ in reader.iter_frames(complex_=False)], np.int64)
    return ground_truth(pose_ns, pos, quat, stamps, scene, cfg), scene, cfg


# --- attribution ---------------------------------------------------------------------------


def _group(name: str, facing: str, scene_planes: dict) -> str:
    """The scene element a scatterer (or mirror / ghost return) belongs to."""
    kind = ""
    if ":" in name:
        kind, name = name.split(":", 1)
    if name.startswith("prop"):
        return "propellers (near range)"
    if name in ("door", "radiator"):
        on_task = (scene_planes[name]["center"][0] > 0) == (scene_planes[facing]["center"][0] > 0)
        where = "on the task wall" if on_task else "on the wall behind"
        return f"{name} ({'mirror' if kind == 'spec' else kind or 'diffuse'}, {where})"
    if kind == "mp":
        return "wall-drone-wall ghost"
    if name == facing:
        return "task wall mirror" if kind == "spec" else "task wall diffuse"
    if name.startswith("wall_x"):
        return "wall behind"
    if name.startswith("wall_y"):
        return "side wall mirror" if kind == "spec" else "side wall diffuse"
    if name in ("floor", "ceiling"):
        return "floor/ceiling"
    if name.startswith("side_"):
        return "side-wall furniture point"
    if name.startswith("tripod"):
        return "MOCAP tripod"
    return name


def frame_contributions(sim, k: int) -> tuple[list[str], np.ndarray, np.ndarray, np.ndarray]:
    """Every return of frame ``k`` at the frame centre, unculled: names, range (m, with the range
    bias), azimuth asin(u_y) (rad) and amplitude (counts), by the simulator's own functions
    (diffuse patches and points, mirror returns and ghosts of each plane, propeller blade
    points)."""
    from radar_repr_ros.sim.synth import plane_returns, scatterer_returns

    cfg, opt = sim.config, sim.options
    t_chirps, t_mid, o, rot, _ = sim.radar_track(k)
    amp, dist, d_radar = scatterer_returns(cfg, opt, sim.scatterers, o, rot)
    names = list(sim.scatterers.names)
    ranges = list(dist)
    uy = list(d_radar[:, 1])
    amps = list(amp)
    for ret in plane_returns(cfg, opt, sim.scene.planes, o, rot):
        names.append(("spec:" if ret.bounces == 1 else "mp:") + ret.plane.name)
        ranges.append(ret.bounces * ret.distance_m)
        uy.append(ret.direction[1])
        amps.append(float(ret.amplitude))
    if opt.propellers:
        a, r, u = sim.propellers.contributions(cfg, sim.mount, t_chirps.ravel(), t_mid, opt)
        names += [f"prop{i}" for i in range(len(a))]
        ranges += list(r.mean(axis=1))
        uy += list(u)
        amps += list(np.abs(a))
    bias = sim.realism.range_bias_m
    theta = np.arcsin(np.clip(np.asarray(uy), -1, 1))
    return names, np.asarray(ranges) + bias, theta, np.asarray(amps)


def attribute_peak(sim, k: int, peak_range_m: float, peak_theta_rad: float, facing: str):
    """(dominant element, {element: power counts^2}) in the RA peak cell of frame ``k``."""
    names, rng, theta, amp = frame_contributions(sim, k)
    dr = sim.config.range_resolution_m
    planes = {p.name: p.to_dict() for p in sim.scene.planes}
    cell = (np.abs(rng - peak_range_m) <= PEAK_CELL_BINS * dr) & (
        np.abs(theta - peak_theta_rad) <= math.radians(PEAK_CELL_DEG)
    )
    power: dict[str, float] = defaultdict(float)
    for i in np.flatnonzero(cell):
        power[_group(names[i], facing, planes)] += float(amp[i]) ** 2
    if not power:
        return "unattributed (noise, sidelobe)", {}
    return max(power, key=power.get), dict(power)


def ra_frame_stats(dsp, frames, config, truth=None, gates=(0.3,), bias_m: float = 0.0) -> dict:
    """The classical estimator's peak of each frame (list of cubes) from the Capon RA map:
    ``range_m[gate]`` (m) per near-range gate, ``theta`` (rad, 0.3 m gate); with ``truth`` (m)
    also ``wall_over_floor_db`` (best cell within +-1 bin of the wall's range truth + bias over
    the map's median at 15-17 m, beyond the room) and ``peak_over_wall_db``."""
    from radar_repr_ros.tasks.baselines import peak_bins

    dr = config.range_resolution_m
    floor_bins = slice(round(15.0 / dr), round(17.0 / dr))
    out: dict = {"range_m": {g: [] for g in gates}, "theta": [], "wall_over_floor_db": []}
    out["peak_over_wall_db"] = []
    for start in range(0, len(frames), 16):
        ra = dsp.ra(np.stack(frames[start : start + 16]))
        for g in gates:
            rpos, cpos, found = peak_bins(ra, config, "RA", g)
            out["range_m"][g].append(rpos * dr)
            if g == gates[0]:
                col = np.nan_to_num(cpos).astype(int)
                out["theta"].append(np.where(found, config.angle_bins_rad[col], np.nan))
                peak = ra[np.arange(len(ra)), np.nan_to_num(rpos).astype(int), col]
        if truth is None:
            continue
        for j in range(len(ra)):
            t = truth[start + j]
            if not np.isfinite(t):
                out["wall_over_floor_db"].append(np.nan)
                out["peak_over_wall_db"].append(np.nan)
                continue
            kb = round((t + bias_m) / dr)
            wall = float(ra[j, kb - 1 : kb + 2].max())
            floor = float(np.median(ra[j, floor_bins]))
            out["wall_over_floor_db"].append(10 * math.log10(wall / floor))
            out["peak_over_wall_db"].append(10 * math.log10(float(peak[j]) / wall))
    out["range_m"] = {g: np.concatenate(v) for g, v in out["range_m"].items()}
    out["theta"] = np.concatenate(out["theta"])
    for key in ("wall_over_floor_db", "peak_over_wall_db"):
        out[key] = np.asarray(out[key], float)
    return out


# --- one seed ------------------------------------------------------------------------------


def run_seed(seed: int, frames: int, arms: list[str], work: Path, keep: bool, log) -> list[dict]:
    """Per-frame records of every arm for one seed."""
    from radar_repr_ros.sim.generate import simulate_bag
    from radar_repr_ros.sim.realism import LAB
    from radar_repr_ros.sim.synth import SimOptions

    bag_arms = {
        "lab": dict(realism="lab", options=SimOptions()),
        "specular_only": dict(realism="lab", options=SimOptions(diffuse=False)),
        "diffuse_only": dict(
            realism=dataclasses.replace(LAB, name="lab_concrete_walls", wall_material="concrete"),
            options=SimOptions(),
        ),
    }
    records: list[dict] = []
    lab = None
    for arm in [a for a in arms if a in bag_arms]:
        t0 = time.perf_counter()
        path = work / f"wall{seed}_{arm}"
        simulate_bag("wall", frames, seed, path, overwrite=True, **bag_arms[arm])
        truth, est, valid, yaw, gt, cfg = evaluate(path)
        extra = None
        if arm == "lab":
            lab = (truth, valid, yaw)
            extra = lab_peak_sources(path, seed, frames, truth, est, valid, gt, cfg)
        records += _records(seed, arm, truth, est, valid, yaw, extra)
        _log_arm(log, seed, arm, truth, est, valid, time.perf_counter() - t0)
        if arm == "lab" and "gate_0p5" in arms:
            t0 = time.perf_counter()
            est05 = evaluate(path, min_range_m=0.5)[1]
            records += _records(seed, "gate_0p5", truth, est05, valid, yaw)
            _log_arm(log, seed, "gate_0p5", truth, est05, valid, time.perf_counter() - t0)
        if not keep:
            for f in sorted(path.glob("*")):
                f.unlink()
            path.rmdir()
    wanted = [a for a in ("no_side_clutter", "no_side_clutter_gate_0p5") if a in arms]
    if wanted and lab is not None:
        t0 = time.perf_counter()
        truth, valid, yaw = lab
        by_gate = no_side_clutter_estimates(seed, frames)
        for arm in wanted:
            est = by_gate[0.5 if arm.endswith("gate_0p5") else 0.3]
            records += _records(seed, arm, truth, est, valid, yaw)
            _log_arm(log, seed, arm, truth, est, valid, time.perf_counter() - t0)
    return records


def evaluate(path: Path, min_range_m: float = 0.3):
    """Classical row of one bag: (truth, estimate, valid, yaw deg, ground truth dict, config)."""
    from radar_repr_ros.tasks.evaluate import evaluate_bag

    ev = evaluate_bag(path, min_range_m=min_range_m)
    gt, scene, cfg = bag_ground_truth(path)
    return (
        ev.truth["distance"],
        ev.estimates["radar"]["distance"],
        ev.valid["distance"],
        wall_yaw_deg(gt, scene),
        gt,
        cfg,
    )


def lab_peak_sources(path: Path, seed: int, frames: int, truth, est, valid, gt, cfg) -> dict:
    """Per frame of the lab bag: the scene element holding the classical peak (None where the
    truth is invalid), and the RA margins of :func:`ra_frame_stats`; the RA peaks are
    recomputed with the evaluator's DSP and must give its estimates."""
    from radar_repr_ros.bag.reader import RadarBagReader
    from radar_repr_ros.dsp import RadarDSP
    from radar_repr_ros.sim.generate import scenario_simulator

    _setup, sim, _ = scenario_simulator("wall", frames, seed, cfg, realism="lab")
    with RadarBagReader(path) as reader:
        cubes = [c for _, c in reader.iter_frames()]
    st = ra_frame_stats(
        RadarDSP(cfg), cubes, cfg, np.where(valid, truth, np.nan), bias_m=sim.realism.range_bias_m
    )
    peak_r = st["range_m"][0.3]
    if not np.allclose(peak_r, est, equal_nan=True):
        raise RuntimeError(f"seed {seed}: re-computed RA peaks differ from evaluate_bag's")
    sources: list = [None] * len(est)
    for k in np.flatnonzero(valid):
        facing = gt["wall_names"][gt["wall_index"][k]]
        sources[k] = attribute_peak(sim, int(k), peak_r[k], st["theta"][k], facing)[0]
    return {
        "peak_source": sources,
        "wall_over_floor_db": st["wall_over_floor_db"],
        "peak_over_wall_db": st["peak_over_wall_db"],
    }


def without_side_clutter(sim) -> None:
    """Drop the side-wall furniture points (``side_a*``, ``side_b*``) from ``sim``'s scatterers;
    everything else (trajectory, noise and realism streams) is untouched."""
    from radar_repr_ros.sim.synth import ScattererSet

    sc = sim.scatterers
    keep = np.array([not n.startswith("side_") for n in sc.names])
    fields = {}
    for f in dataclasses.fields(ScattererSet):
        value = getattr(sc, f.name)
        fields[f.name] = (
            [n for n, kk in zip(value, keep, strict=True) if kk]
            if f.name == "names"
            else value[keep]
        )
    sim.scatterers = ScattererSet(**fields)


def no_side_clutter_estimates(seed: int, frames: int) -> dict[float, np.ndarray]:
    """Classical estimates (per near-range gate 0.3 and 0.5 m) of the lab bag's frames
    re-synthesized without the side-wall furniture."""
    from radar_repr_ros.dsp import RadarDSP
    from radar_repr_ros.sim.generate import scenario_simulator

    _setup, sim, _ = scenario_simulator("wall", frames, seed, realism="lab")
    without_side_clutter(sim)
    cubes = []
    for k in range(frames):
        iq = sim.frame(k)[0]
        cubes.append(iq[..., 0].astype(np.float32) + 1j * iq[..., 1].astype(np.float32))
    return ra_frame_stats(RadarDSP(sim.config), cubes, sim.config, gates=(0.3, 0.5))["range_m"]


def _records(seed, arm, truth, est, valid, yaw, extra=None) -> list[dict]:
    out = []
    for k in range(len(truth)):
        if not valid[k] or not np.isfinite(yaw[k]):
            continue
        rec = {
            "seed": seed,
            "arm": arm,
            "frame": k,
            "truth": float(truth[k]),
            "est": float(est[k]),
            "err": float(est[k] - truth[k]),
            "yaw_deg": float(yaw[k]),
        }
        if extra is not None and extra["peak_source"][k] is not None:
            rec["peak_source"] = extra["peak_source"][k]
            for key in ("wall_over_floor_db", "peak_over_wall_db"):
                rec[key] = round(float(extra[key][k]), 2)
        out.append(rec)
    return out


def _log_arm(log, seed, arm, truth, est, valid, seconds) -> None:
    err = (np.asarray(est) - truth)[valid]
    rmse = math.sqrt(float(np.nanmean(err**2))) if len(err) else float("nan")
    took = f" ({seconds:.0f} s)" if seconds is not None else ""
    log(
        f"seed {seed} {arm:16s}: {int(valid.sum())} frames, RMSE {rmse:.2f} m,"
        f" gross under {np.mean(err < -GROSS_M):.0%}, over {np.mean(err > GROSS_M):.0%}{took}"
    )


# --- statistics ----------------------------------------------------------------------------


def _stats(err: np.ndarray) -> dict:
    if not len(err):
        return {"n": 0}
    inl = np.abs(err) <= GROSS_M
    under = err < -GROSS_M
    sq = float(np.sum(err**2))
    return {
        "n": int(len(err)),
        "rmse_m": math.sqrt(float(np.mean(err**2))),
        "median_inlier_error_m": float(np.median(err[inl])) if inl.any() else None,
        "gross_under_share": float(np.mean(under)),
        "gross_over_share": float(np.mean(err > GROSS_M)),
        "median_gross_under_m": float(np.median(err[under])) if under.any() else None,
        "sq_error_share_gross_under": float(np.sum(err[under] ** 2) / sq) if sq > 0 else 0.0,
    }


def summarize(records: list[dict], arms: list[str]) -> dict:
    out: dict = {"gross_m": GROSS_M, "yaw_edges_deg": list(YAW_EDGES), "arms": {}}
    for arm in arms:
        rows = [r for r in records if r["arm"] == arm]
        err = np.array([r["err"] for r in rows])
        ayaw = np.abs([r["yaw_deg"] for r in rows])
        truth = np.array([r["truth"] for r in rows])
        per_bin = []
        for lo, hi in zip(YAW_EDGES[:-1], YAW_EDGES[1:], strict=True):
            m = (ayaw >= lo) & (ayaw < hi)
            per_bin.append({"yaw_deg": [lo, hi], **_stats(err[m])})
        per_dist = []
        for lo, hi in ((0, 4), (4, 6), (6, 8), (8, 10)):
            m = (truth >= lo) & (truth < hi)
            per_dist.append({"distance_m": [lo, hi], **_stats(err[m])})
        out["arms"][arm] = {
            "label": ARM_LABELS[arm],
            "all": _stats(err),
            "by_abs_yaw": per_bin,
            "by_distance": per_dist,
        }
    lab = [r for r in records if r["arm"] == "lab" and "peak_source" in r]
    gross = [r for r in lab if r["err"] < -GROSS_M]
    src = Counter(r["peak_source"] for r in gross)
    out["lab_gross_under_sources"] = {
        name: {
            "frames": n,
            "share": n / len(gross),
            "median_peak_range_m": float(
                np.median([r["est"] for r in gross if r["peak_source"] == name])
            ),
        }
        for name, n in src.most_common()
    }
    out["lab_all_frame_sources"] = dict(Counter(r["peak_source"] for r in lab).most_common())
    margins = []
    for lo, hi in zip(YAW_EDGES[:-1], YAW_EDGES[1:], strict=True):
        rows = [r for r in lab if lo <= abs(r["yaw_deg"]) < hi]
        under = [r for r in rows if r["err"] < -GROSS_M]

        def med(rs, key):
            vals = [r[key] for r in rs if np.isfinite(r[key])]
            return float(np.median(vals)) if vals else None

        margins.append(
            {
                "yaw_deg": [lo, hi],
                "n": len(rows),
                "n_gross_under": len(under),
                "wall_over_floor_db_all": med(rows, "wall_over_floor_db"),
                "wall_over_floor_db_gross_under": med(under, "wall_over_floor_db"),
                "peak_over_wall_db_gross_under": med(under, "peak_over_wall_db"),
            }
        )
    out["lab_ra_margins_by_abs_yaw"] = margins
    return out


def markdown(summary: dict, seeds: list[int], frames: int, command: str) -> str:
    lines = [
        "# Wall realism: classical wall-distance error against |yaw|",
        "",
        f"Seeds {seeds[0]}-{seeds[-1]}, {frames} frames each; gross = |error| > {GROSS_M} m.",
        f"`{command}`",
        "",
        "| arm | frames | RMSE m | gross under | gross over | sq. err. from under |",
        "|---|---|---|---|---|---|",
    ]
    for s in summary["arms"].values():
        a = s["all"]
        lines.append(
            f"| {s['label']} | {a['n']} | {a['rmse_m']:.2f} | {a['gross_under_share']:.0%} |"
            f" {a['gross_over_share']:.0%} | {a['sq_error_share_gross_under']:.0%} |"
        )
    arms = list(summary["arms"])
    lines += [
        "",
        "Gross under-estimate share (and RMSE, m) per |yaw| bin:",
        "",
        "| abs(yaw) deg | " + " | ".join(arms) + " |",
        "|---|" + "---|" * len(arms),
    ]
    for i, (lo, hi) in enumerate(zip(YAW_EDGES[:-1], YAW_EDGES[1:], strict=True)):
        cells = []
        for arm in arms:
            b = summary["arms"][arm]["by_abs_yaw"][i]
            cells.append(
                f"{b['gross_under_share']:.0%} ({b['rmse_m']:.2f}), n={b['n']}" if b["n"] else "-"
            )
        lines.append(f"| {lo}-{hi} | " + " | ".join(cells) + " |")
    lab = summary["arms"]["lab"]
    lines += [
        "",
        "lab, median error of the inliers (|error| <= 1 m) per |yaw| bin: "
        + ", ".join(
            f"{b['yaw_deg'][0]}-{b['yaw_deg'][1]}: {b['median_inlier_error_m']:+.2f}"
            for b in lab["by_abs_yaw"]
            if b["n"] and b["median_inlier_error_m"] is not None
        ),
        "",
        "lab, by true distance: "
        + ", ".join(
            f"{b['distance_m'][0]}-{b['distance_m'][1]} m: gross under"
            f" {b['gross_under_share']:.0%} (n={b['n']})"
            for b in lab["by_distance"]
            if b["n"]
        ),
        "",
        "What holds the RA peak of the lab gross under-estimates:",
        "",
        "| scene element | frames | share | median peak range m |",
        "|---|---|---|---|",
    ]
    for name, s in summary["lab_gross_under_sources"].items():
        lines.append(
            f"| {name} | {s['frames']} | {s['share']:.0%} | {s['median_peak_range_m']:.2f} |"
        )
    lines += [
        "",
        "lab, Capon RA map: the task wall's best cell (+-1 bin of its true range) over the map's"
        " median at 15-17 m (noise), and the winning peak over that wall cell (medians, dB):",
        "",
        "| abs(yaw) deg | wall/noise, all frames | wall/noise, gross under"
        " | peak/wall, gross under |",
        "|---|---|---|---|",
    ]

    def db(v):
        return "-" if v is None else f"{v:.1f}"

    for m in summary["lab_ra_margins_by_abs_yaw"]:
        if m["n"]:
            lines.append(
                f"| {m['yaw_deg'][0]}-{m['yaw_deg'][1]} | {db(m['wall_over_floor_db_all'])} |"
                f" {db(m['wall_over_floor_db_gross_under'])} (n={m['n_gross_under']}) |"
                f" {db(m['peak_over_wall_db_gross_under'])} |"
            )
    return "\n".join(lines) + "\n"


def plot(summary: dict, path: Path) -> None:
    from radar_repr_ros.plotting import new_figure, save_figure

    fig = new_figure(9.0, 7.0)
    ax_err, ax_gross = fig.add_subplot(2, 1, 1), fig.add_subplot(2, 1, 2)
    centres = [(lo + hi) / 2 for lo, hi in zip(YAW_EDGES[:-1], YAW_EDGES[1:], strict=True)]
    markers = dict(zip(summary["arms"], "osD^vP", strict=False))
    for arm, s in summary["arms"].items():
        rows = s["by_abs_yaw"]
        ok = [i for i, b in enumerate(rows) if b["n"]]
        x = [centres[i] for i in ok]
        style = dict(marker=markers[arm], lw=2.5 if arm == "lab" else 1.2, label=s["label"])
        ax_err.plot(x, [rows[i]["rmse_m"] for i in ok], **style)
        ax_gross.plot(x, [100 * rows[i]["gross_under_share"] for i in ok], **style)
    lab = summary["arms"]["lab"]["by_abs_yaw"]
    ok = [i for i, b in enumerate(lab) if b["n"]]
    ax_gross.bar(
        [centres[i] for i in ok],
        [100 * lab[i]["gross_over_share"] for i in ok],
        width=3.0,
        color="0.8",
        label="lab: gross over-estimates (> +1 m)",
        zorder=0,
    )
    ax_err.set_ylabel("classical RMSE per bin, m")
    ax_err.set_title("Classical wall distance (highest RA peak) against |yaw| to the wall")
    ax_err.grid(alpha=0.3)
    ax_err.legend(fontsize=7)
    ax_gross.set_ylabel("gross under-estimates (< -1 m), %")
    ax_gross.set_xlabel("|yaw| between boresight and wall normal, deg (bin centres)")
    ax_gross.grid(alpha=0.3)
    ax_gross.legend(fontsize=7)
    for ax in (ax_err, ax_gross):
        ax.set_xticks(list(YAW_EDGES))
    save_figure(fig, str(path))


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    command = "scripts/wall_realism.py " + " ".join(
        sys.argv[1:] if argv is None else [str(a) for a in argv]
    )

    def log(msg: str) -> None:
        print(msg, flush=True)

    log(
        f"wall_realism: {len(args.seeds)} bag(s) x {args.frames} frames, seeds"
        f" {args.seeds[0]}-{args.seeds[-1]}, arms {', '.join(args.arms)}"
    )
    records: list[dict] = []
    with tempfile.TemporaryDirectory(prefix="wall_realism_") as tmp:
        work = args.work or Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        for i, seed in enumerate(args.seeds):
            log(f"[{i + 1}/{len(args.seeds)}] seed {seed}")
            records += run_seed(seed, args.frames, args.arms, work, args.work is not None, log)
    summary = summarize(records, args.arms)
    summary["seeds"] = args.seeds
    summary["frames"] = args.frames
    summary["command"] = command
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "wall_realism.json").write_text(
        json.dumps({"summary": summary, "frames_table": records}, indent=1) + "\n"
    )
    md = markdown(summary, args.seeds, args.frames, command)
    (args.out / "wall_realism.md").write_text(md)
    plot(summary, args.out / "wall_realism.png")
    print()
    print(md)
    log(f"wrote {args.out}/wall_realism.png, .json, .md")
    return 0


if __name__ == "__main__":
    sys.exit(main())
