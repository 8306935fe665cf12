"""``radar-repr info BAG``: topics, timing, radar config (with derived values) and scene of a
bag."""

from __future__ import annotations

import json
import sys


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "info",
        help="describe a radar bag",
        description="Print the topics (types, counts, QoS), duration and frame rate, the radar "
        "config with its derived values, the scene summary and the radar mount of a rosbag2 "
        "MCAP bag.",
    )
    p.add_argument("bag", metavar="BAG", help="bag directory (or its .mcap file)")
    p.add_argument("--json", action="store_true", help="print one machine-readable JSON object")
    p.set_defaults(func=run)


def _fmt(value) -> str:
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)


def _size(n: int) -> str:
    for unit in ("B", "KiB", "MiB", "GiB"):
        if n < 1024 or unit == "GiB":
            return f"{n:.1f} {unit}" if unit != "B" else f"{n} B"
        n /= 1024
    return f"{n} B"  # pragma: no cover


def format_summary(s: dict) -> str:
    """Human-readable text of :func:`radar_repr_ros.bag.reader.bag_summary`."""
    lines = []
    comp = ", ".join(s["chunk_compression"]) or "none"
    lines.append(
        f"bag:        {s['path']} ({_size(s['size_bytes'])}, {s['storage']}, "
        f"chunk compression {comp})"
    )
    rate = f"{s['frame_rate_hz']:.3f} Hz" if s["frame_rate_hz"] else "n/a"
    lines.append(f"duration:   {s['duration_s']:.3f} s, {s['message_count']} messages")
    lines.append(
        f"frames:     {s['frame_count']} of {' x '.join(map(str, s['cube_shape']))} (C x V x S),"
        f" {rate} measured, {s['config']['frame_rate_hz']:g} Hz configured,"
        f" {s['frames_decoded']} decoded and checked"
    )
    lines.append("topics:")
    width = max((len(t) for t in s["topics"]), default=0)
    twidth = max((len(v["type"]) for v in s["topics"].values()), default=0)
    for topic, info in s["topics"].items():
        qos = "; ".join(info["qos"])
        lines.append(f"  {topic:<{width}}  {info['type']:<{twidth}}  {info['count']:>7}  {qos}")
    lines.append("radar config:")
    for key, value in s["config"].items():
        lines.append(f"  {key} = {_fmt(value)}")
    lines.append("derived:")
    for key, value in s["derived"].items():
        lines.append(f"  {key} = {_fmt(value)}")
    scene = s["scene"]
    if scene is None:
        lines.append("scene:      none")
    else:
        planes = "?" if scene["num_planes"] is None else scene["num_planes"]
        points = "?" if scene["num_points"] is None else scene["num_points"]
        lines.append(
            f"scene:      name={scene['name']}, seed={scene['seed']}, planes={planes}, "
            f"points={points}"
        )
    mount = s["radar_mount"]
    if mount is None:
        lines.append("radar mount: none")
    else:
        t = ", ".join(_fmt(float(x)) for x in mount.get("translation", []))
        q = ", ".join(_fmt(float(x)) for x in mount.get("rotation_xyzw", []))
        lines.append(
            f"radar mount: {mount.get('parent')} -> {mount.get('child')}, translation [{t}] m,"
            f" rotation xyzw [{q}]"
        )
    return "\n".join(lines)


def run(args) -> int:
    from ..bag.reader import bag_summary

    summary = bag_summary(args.bag)
    if args.json:
        json.dump(summary, sys.stdout, indent=2, sort_keys=False)
        sys.stdout.write("\n")
    else:
        print(format_summary(summary))
    return 0
