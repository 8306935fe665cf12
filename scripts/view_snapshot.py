#!/usr/bin/env python3
"""A picture of the live view: the panels of the shipped Foxglove layout
(foxglove/radar_repr.json), drawn from what viz_node served during a real run.

    python scripts/view_snapshot.py bags/demo_target --out docs/view_snapshot.png

It runs ``radar-repr pipeline BAG --view --record-view FILE`` (the whole node graph, in this
process, on a private ROS domain), reads the recording back with the channels' own schemas
(radar_repr_ros.viz.recording) and draws, for one frame, the layout's panels: the RD and RA
images with their estimate marks, the scene from above with the drone's track and the
estimates, the latent, the running Table II and the four traces of estimate against truth.
It is not a screenshot of the Foxglove app (this machine has no display to run it on): every
pixel of the map panels is the served image, every mark and trace the served value.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from radar_repr_ros.geometry import quat_to_matrix  # noqa: E402
from radar_repr_ros.tasks.ground_truth import TASK_UNITS, TASKS  # noqa: E402
from radar_repr_ros.viz.layout import SERIES_LABELS, TASK_TITLES  # noqa: E402
from radar_repr_ros.viz.recording import read_view  # noqa: E402
from radar_repr_ros.viz.view import COLOURS  # noqa: E402


def record(bag: str, out: Path, model: str) -> None:
    from radar_repr_ros.cli.main import main as cli

    argv = ["pipeline", bag, "--model", model, "--view", "--port", "0"]
    code = cli([*argv, "--record-view", str(out), "--quiet"])
    if code != 0:
        raise SystemExit(f"view_snapshot: the pipeline failed (exit {code})")


def _image(msg) -> np.ndarray:
    return np.frombuffer(msg.data, np.uint8).reshape(msg.height, msg.width, 3)


def _at(series, stamp):
    """The last message of ``series`` logged at ``stamp`` (None if none)."""
    found = [m for t, m in series if t == stamp]
    return found[-1] if found else None


def _pose(p) -> tuple[np.ndarray, np.ndarray]:
    o = p.orientation
    return (
        np.array([p.position.x, p.position.y, p.position.z]),
        quat_to_matrix(np.array([o.x, o.y, o.z, o.w])),
    )


def draw(view: dict, config, out: Path, index: float) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle, Polygon

    rd_series = view["/viz/range_doppler"]
    stamp = rd_series[int(index * (len(rd_series) - 1))][0]
    t0 = rd_series[0][0]
    fig = plt.figure(figsize=(17, 9.5))
    grid = fig.add_gridspec(4, 3, width_ratios=[1.0, 1.3, 1.2], hspace=0.55, wspace=0.25)

    # --- column 1: the two maps with the marks of this frame --------------------------------
    dr = config.range_resolution_m
    for row, (_kind, topic, title, cols) in enumerate(
        (
            ("rd", "/viz/range_doppler", "range-Doppler (dB)", "velocity bin"),
            ("ra", "/viz/range_azimuth", "range-azimuth, Capon (dB)", "angle bin (left is left)"),
        )
    ):
        ax = fig.add_subplot(grid[2 * row : 2 * row + 2, 0])
        img = _image(_at(view[topic], stamp))
        ax.imshow(img, aspect="auto", interpolation="nearest")
        marks = _at(view.get(topic + "/annotations", []), stamp)
        for c, text in zip(
            marks.circles if marks else [], marks.texts if marks else [], strict=False
        ):
            colour = (c.outline_color.r, c.outline_color.g, c.outline_color.b)
            ax.add_patch(Circle((c.position.x, c.position.y), 3.5, fill=False, ec=colour, lw=2))
            ax.text(c.position.x + 5, c.position.y - 3, text.text, color=colour, fontsize=8)
        h = img.shape[0]
        ticks = np.arange(0, h, 32)
        ax.set_yticks(h - 0.5 - ticks, [f"{k * dr:.1f}" for k in ticks])
        ax.set(ylabel="range (m)", xlabel=cols, title=f"{title}, t = {(stamp - t0) / 1e9:.1f} s")
        ax.set_ylim(h - 0.5, h - 0.5 - 128)  # the near half, where the scene is

    # --- column 2: the scene from above, the latent, the running table ----------------------
    ax = fig.add_subplot(grid[0:2, 1])
    scene = view["/viz/scene"][-1][1]
    for entity in scene.entities:
        for cube in entity.cubes:
            centre, rot = _pose(cube.pose)
            if abs(rot[2, 2]) > 0.7:
                continue  # floor and ceiling: seen from above they would cover everything
            s = np.array([cube.size.x, cube.size.y, cube.size.z]) / 2
            corners = np.array([[a, b, c] for a in (-1, 1) for b in (-1, 1) for c in (-1, 1)])
            xy = (centre + (corners * s) @ rot.T)[:, :2]
            from scipy.spatial import ConvexHull

            hull = xy[ConvexHull(xy).vertices]
            colour = (cube.color.r, cube.color.g, cube.color.b)
            ax.add_patch(Polygon(hull, closed=True, fc=colour, ec="k", lw=0.5, alpha=0.8))
    tf = view["/viz/tf"]
    track = [
        (t, tr.translation, tr.rotation)
        for t, m in tf
        for tr in m.transforms
        if tr.child_frame_id.endswith("base_link")
    ]
    mount = next(
        tr for _t, m in tf for tr in m.transforms if tr.child_frame_id.endswith("radar_link")
    )
    xs = np.array([[v.x, v.y] for _t, v, _q in track])
    ax.plot(xs[:, 0], xs[:, 1], c="0.3", lw=1, label="drone (MOCAP)")
    t_now, p_now, q_now = min(track, key=lambda e: abs(e[0] - stamp))
    base = np.array([p_now.x, p_now.y, p_now.z])
    base_rot = quat_to_matrix(np.array([q_now.x, q_now.y, q_now.z, q_now.w]))
    m_t = np.array([mount.translation.x, mount.translation.y, mount.translation.z])
    m_q = mount.rotation
    radar_rot = base_rot @ quat_to_matrix(np.array([m_q.x, m_q.y, m_q.z, m_q.w]))
    radar = base + base_rot @ m_t
    ax.arrow(*radar[:2], *(0.8 * radar_rot[:2, 0]), width=0.05, color="k")
    est = _at(view.get("/viz/estimates_3d", []), stamp)
    for entity in est.entities if est else []:
        method = entity.id.split("/")[-1]
        for sphere in entity.spheres:
            p = np.array([sphere.pose.position.x, sphere.pose.position.y, sphere.pose.position.z])
            w = radar + radar_rot @ p
            if method == "truth":  # a ring: the rows' estimates may lie right on it
                ax.scatter(*w[:2], s=160, fc="none", ec="k", lw=1.5, zorder=6, label=method)
            else:
                ax.scatter(*w[:2], s=50, color=COLOURS[method], ec="k", zorder=5, label=method)
    ax.set_aspect("equal")
    ax.set(xlabel="x (m, mocap)", ylabel="y (m)", title="3-D scene, seen from above")
    ax.legend(fontsize=8, loc="upper left")

    ax = fig.add_subplot(grid[2, 1])
    latent = _at(view["/viz/latent"], stamp) or view["/viz/latent"][-1][1]
    dims = np.arange(len(latent["mean"]))
    ax.bar(dims, latent["mean"], yerr=latent["std"], color="#d62728", ecolor="0.5")
    ax.set(xlabel="latent dimension", title="latent on /radar/latent: mean +- std")

    ax = fig.add_subplot(grid[3, 1])
    ax.axis("off")
    table = view["/viz/metrics"][-1][1]["table"] if view.get("/viz/metrics") else []
    cells = [
        [r["row"], r["task"], f"{r['n']:.0f}", f"{r['rmse']:.3f}", f"{r['median']:+.3f}",
         f"{r['iqr']:.3f}"]
        for r in table
        if r["rmse"] is not None
    ]  # fmt: skip
    if cells:
        t = ax.table(
            cells,
            colLabels=["row", "task", "n", "RMSE", "median", "IQR"],
            colWidths=[0.2, 0.26, 0.1, 0.13, 0.14, 0.13],
            loc="center",
        )
        t.auto_set_font_size(False)
        t.set_fontsize(8)
    ax.set_title("running Table II (evaluator)")

    # --- column 3: the traces of estimate against truth -----------------------------------
    for row, task in enumerate(TASKS):
        ax = fig.add_subplot(grid[row, 2])
        for method in ("truth", "learned", "classical"):
            series = view.get(f"/viz/{method}/{task}", [])
            pts = [((t - t0) / 1e9, m["value"]) for t, m in series if m["value"] is not None]
            if pts:
                x, y = zip(*pts, strict=True)
                ax.plot(
                    x, y, ls="--" if method == "truth" else "-",
                    color="k" if method == "truth" else COLOURS[method], lw=1.3,
                    label=SERIES_LABELS[method],
                )  # fmt: skip
        ax.axvline((stamp - t0) / 1e9, c="0.6", lw=0.8)
        ax.set(title=TASK_TITLES[task], ylabel=TASK_UNITS[task])
        if row == 0:
            ax.legend(fontsize=7, loc="best")
    ax.set_xlabel("time (s)")
    fig.suptitle(
        "radar_repr_ros live view: the panels of foxglove/radar_repr.json, drawn from what "
        "viz_node served",
        fontsize=12,
    )
    fig.savefig(out, dpi=100, bbox_inches="tight")
    plt.close(fig)
    return out


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("bag", help="a bag to replay through the graph (e.g. bags/demo_target)")
    p.add_argument("--out", default="docs/view_snapshot.png", help="the PNG to write")
    p.add_argument("--model", default="rd_ra", help="the learned row (default rd_ra)")
    p.add_argument("--at", type=float, default=0.6, help="which frame: 0 first .. 1 last")
    p.add_argument("--mcap", default="", help="keep the recording here (default: a temp file)")
    p.add_argument("--redraw", action="store_true", help="reuse --mcap if it exists")
    args = p.parse_args()
    from radar_repr_ros.bag.reader import RadarBagReader

    with RadarBagReader(args.bag) as reader:
        config = reader.config
    mcap = Path(args.mcap) if args.mcap else Path(tempfile.mkdtemp()) / "view.mcap"
    if not (args.redraw and mcap.exists()):
        record(args.bag, mcap, args.model)
    view = read_view(mcap)
    print(f"wrote {draw(view, config, Path(args.out), args.at)} (recording: {mcap})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
