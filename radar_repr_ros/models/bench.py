"""``radar-repr bench encoder``: encoder inference per frame, batch 1, one thread (goals: <= 3 ms
for the RD / RA encoders, <= 20 ms for the chirp encoders), with the shipped weights (random
weights of the same architecture when none are shipped)."""

from __future__ import annotations

import json


def run(args) -> int:
    from radar_repr_ros.models.export import bench_encoders

    repeats = max(10, int(getattr(args, "repeats", 20) or 20) * 3)
    rows = bench_encoders(repeats=repeats, threads=1)
    print(f"encoder inference, batch 1, 1 thread (median of {repeats})")
    print(
        f"{'kind':<10} {'params':>9} {'network ms':>11} {'+ preprocessing ms':>19} "
        f"{'goal ms':>8}  verdict"
    )
    for r in rows:
        verdict = (
            "PASS" if r["net_ms"] <= r["goal_ms"] else f"MISS by {r['net_ms'] / r['goal_ms']:.2f}x"
        )
        print(
            f"{r['kind']:<10} {r['params']:>9} {r['net_ms']:>11.2f} "
            f"{r['with_preprocessing_ms']:>19.2f} {r['goal_ms']:>8.1f}  {verdict}"
        )
    if getattr(args, "json", None):
        with open(args.json, "w", encoding="utf-8") as f:
            json.dump({"encoder": rows}, f, indent=1)
    return 0
