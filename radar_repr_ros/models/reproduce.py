"""Helpers of ``scripts/reproduce_models.sh``: pack the trained weights, write the summary.

python -m radar_repr_ros.models.reproduce pack KIND MODEL_DIR W32_DIR W16_DIR
python -m radar_repr_ros.models.reproduce summary OUT_DIR --wall-seconds S
"""

from __future__ import annotations

import argparse
import json
import math
import shutil
from pathlib import Path

from radar_repr_ros.models.paths import KINDS, ROWS
from radar_repr_ros.rows import ROW_NAMES
from radar_repr_ros.tasks.ground_truth import TASKS

#: The paper's Table II (real data): RMSE / median / IQR per task.
PAPER_TABLE2 = {
    "radar": [(1.32, 0.43, 0.51), (0.20, -0.02, 0.28), (0.48, 0.20, 0.14), (0.14, 0.03, 0.07)],
    "RDVAE": [(0.75, -0.05, 0.59), (0.14, 0.02, 0.17), (0.19, 0.03, 0.22), (0.17, 0.02, 0.19)],
    "RAVAE": [(0.86, 0.00, 0.70), (0.28, -0.06, 0.37), (0.23, 0.04, 0.25), (0.11, -0.01, 0.13)],
    "CVAE": [(0.84, 0.00, 0.75), (0.48, -0.19, 0.61), (0.28, 0.08, 0.31), (0.18, 0.00, 0.20)],
    "CVAE+FFT": [(0.89, 0.00, 0.87), (0.48, -0.16, 0.57), (0.24, 0.06, 0.32), (0.18, 0.01, 0.20)],
}


def pack(kind: str, model_dir: Path, w32: Path, w16: Path) -> None:
    """The trained encoder of ``kind`` into ``w32`` (as trained) and ``w16`` (stored as
    float16)."""
    from radar_repr_ros.models.weights import read_weights, save_weights

    for d in (w32, w16):
        d.mkdir(parents=True, exist_ok=True)
    enc = model_dir / f"{kind}_encoder.safetensors"
    shutil.copy2(enc, w32 / enc.name)
    tensors, meta = read_weights(enc, kind=kind, part="encoder")
    save_weights(w16 / enc.name, tensors, meta, fp16=True)


def _fmt(v, digits=3):
    return (
        "-" if v is None or (isinstance(v, float) and not math.isfinite(v)) else f"{v:.{digits}f}"
    )


def bandwidth(config) -> dict[str, int]:
    """Bytes per frame of each representation on the wire."""
    adc = config.num_chirps * config.num_virtual * config.num_samples * 2 * 2  # int16 I and Q
    return {
        "raw ADC cube (int16 I/Q)": adc,
        "RD map (float32)": config.num_samples * config.num_chirps * 4,
        "RA map (float32)": config.num_samples * config.num_angle_bins * 4,
        "first chirp pair, CVAE input (int16 I/Q)": config.num_virtual
        * config.num_samples
        * 2
        * 2,
        "latent mean (32 x float32)": 32 * 4,
        "latent mean + std (64 x float32)": 64 * 4,
    }


def _fp16_drift(rows16: dict, rows32: dict) -> float:
    """The largest relative change of an RMSE between the fp16 and the fp32 table."""
    drift = 0.0
    for m, per in rows16.items():
        for t, s in per.items():
            a, b = s.get("rmse"), rows32.get(m, {}).get(t, {}).get("rmse")
            if a is not None and b:
                drift = max(drift, abs(a - b) / abs(b))
    return drift


def _model_rows(out: Path) -> dict:
    """Training figures of each trained kind (``models/KIND/metrics.json``) and its heads' fit."""
    from radar_repr_ros.models.weights import read_weights

    models = {}
    for kind in KINDS:
        mj = out / "models" / kind / "metrics.json"
        if not mj.is_file():
            continue
        m = json.loads(mj.read_text())
        _, hmeta = read_weights(out / "weights_fp16" / f"{kind}_heads.safetensors")
        models[kind] = {
            "row": ROWS[kind],
            "epochs": m["epochs_run"],
            "steps": m["steps"],
            "stop": m["stop_reason"],
            "train_frames": m["train_frames"],
            "train_frames_per_s": m["train_frames_per_s"],
            "minutes": m["wall_minutes"],
            "final_lambda": m["final_lambda"],
            "heldout_mse": m.get("heldout", {}).get("mse"),
            "active_fraction": m.get("heldout", {}).get("active_fraction"),
            "heads_fit": hmeta.get("fit"),
        }
    return models


def _bench_rows(out: Path) -> dict:
    """The encoder bench per kind (``bench_encoder.json``), {} without one."""
    if not (out / "bench_encoder.json").is_file():
        return {}
    return {r["kind"]: r for r in json.loads((out / "bench_encoder.json").read_text())["encoder"]}


def _best_learned(rows: dict) -> dict[str, tuple[float, str]]:
    """Per task, ``(rmse, row)`` of the learned row with the lowest RMSE."""
    best_learned = {}
    for t in TASKS:
        cands = [
            (rows[r][t]["rmse"], r)
            for r in rows
            if r != "radar" and t in rows[r] and rows[r][t]["rmse"] is not None
        ]
        if cands:
            best_learned[t] = min(cands)
    return best_learned


def _table2_lines(wall_seconds: float, bags: list, rows: dict) -> list[str]:
    """The summary's title and Table II, simulated rows then the paper's."""
    lines = [
        "# Reproduction summary (simulated data)",
        "",
        f"Wall-clock time: {wall_seconds / 60:.1f} min on this machine.",
        "",
        f"Held-out evaluation bags: {', '.join(Path(b['path']).name for b in bags)}",
        "",
        "## Table II: RMSE / median / IQR (simulated, held-out seeds) vs the paper (real data)",
        "",
        "| model | Distance (i) [m] | Velocity (ii) [m/s] | Target distance (iii) [m] "
        "| Target angle (iv) [rad] |",
        "|---|---|---|---|---|",
    ]
    for r in ROW_NAMES:
        if r in rows:
            cells = [
                " / ".join(_fmt(rows[r].get(t, {}).get(k)) for k in ("rmse", "median", "iqr"))
                for t in TASKS
            ]
            lines.append(f"| {r}, simulated | " + " | ".join(cells) + " |")
    for r, vals in PAPER_TABLE2.items():
        lines.append(
            f"| {r}, paper (real) | "
            + " | ".join(" / ".join(f"{v:.2f}" for v in trio) for trio in vals)
            + " |"
        )
    return lines


def _verdict_lines(rows: dict, drift: float, best_learned: dict) -> list[str]:
    """The fp16 drift and, per task, whether the best learned row beats the radar baseline."""
    lines = [
        "",
        f"fp16 storage moves the RMSEs by at most {drift * 100:.2f} % "
        "(fp32 table in table2_fp32/).",
        "",
    ]
    for t in TASKS:
        if (
            t in best_learned
            and "radar" in rows
            and rows["radar"].get(t, {}).get("rmse") is not None
        ):
            v, r = best_learned[t]
            base = rows["radar"][t]["rmse"]
            verdict = "beats or matches" if v <= base else "does NOT beat"
            lines.append(
                f"- {t}: best learned {r} {v:.3f} {verdict} the radar baseline {base:.3f}"
            )
    return lines


def _model_lines(models: dict, bench: dict) -> list[str]:
    """The Models table: training figures, held-out reconstruction, encoder time."""
    lines = [
        "",
        "## Models",
        "",
        "| model | epochs / steps (stop) | train frames | training frames/s | minutes "
        "| held-out recon MSE | active dims | encoder ms (batch 1, 1 thread) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for kind, m in models.items():
        mse = ", ".join(f"{k} {v:.2e}" for k, v in (m["heldout_mse"] or {}).items())
        act = (
            _fmt(100 * m["active_fraction"], 0) + " %" if m["active_fraction"] is not None else "-"
        )
        b = bench.get(kind, {})
        lines.append(
            f"| {m['row']} | {m['epochs']} / {m['steps']} ({m['stop']}) | {m['train_frames']} | "
            f"{_fmt(m['train_frames_per_s'], 1)} | {_fmt(m['minutes'], 1)} | {mse} | {act} | "
            f"{_fmt(b.get('net_ms'), 2)} |"
        )
    return lines


def _bandwidth_lines(bw: dict[str, int]) -> list[str]:
    """The bandwidth table: bytes per frame of each representation, against the raw cube."""
    lines = [
        "",
        "## Bandwidth per frame",
        "",
        "| representation | bytes | vs raw ADC |",
        "|---|---|---|",
    ]
    for k, v in bw.items():
        lines.append(f"| {k} | {v:,} | 1/{bw['raw ADC cube (int16 I/Q)'] / v:,.0f} |")
    return lines


def summary(out: Path, wall_seconds: float) -> dict:
    """``summary.json`` and ``summary.md`` (also printed) of a reproduction run in ``out``."""
    from radar_repr_ros.config import RadarConfig

    res16 = json.loads((out / "table2" / "results.json").read_text())
    res32 = json.loads((out / "table2_fp32" / "results.json").read_text())
    rows = res16["results"]
    drift = _fp16_drift(rows, res32["results"])
    models = _model_rows(out)
    bench = _bench_rows(out)
    bw = bandwidth(RadarConfig())
    best_learned = _best_learned(rows)
    data = {
        "wall_seconds": wall_seconds,
        "bags": res16["bags"],
        "table2": rows,
        "fp16_max_rmse_change": drift,
        "models": models,
        "bench": bench,
        "bandwidth_bytes": bw,
        "best_learned": {t: {"row": r, "rmse": v} for t, (v, r) in best_learned.items()},
    }
    (out / "summary.json").write_text(json.dumps(data, indent=1))
    lines = (
        _table2_lines(wall_seconds, res16["bags"], rows)
        + _verdict_lines(rows, drift, best_learned)
        + _model_lines(models, bench)
        + _bandwidth_lines(bw)
    )
    (out / "summary.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return data


def restamp(weights_dir: Path) -> list[Path]:
    """Float16 encoders written before ``rounded_from`` existed carry their float32 source's id
    as ``weights_id``: rewrite their metadata (tensors unchanged) so that ``weights_id`` is the
    hash of the stored tensors and ``rounded_from`` names the source.  Returns the files
    rewritten."""
    from radar_repr_ros.models.weights import read_weights, save_weights

    done = []
    for path in sorted(Path(weights_dir).glob("*_encoder.safetensors")):
        tensors, meta = read_weights(path)
        if meta.get("dtype") == "float16" and "rounded_from" not in meta:
            save_weights(path, tensors, meta, fp16=True)
            done.append(path)
    return done


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m radar_repr_ros.models.reproduce")
    sub = p.add_subparsers(dest="cmd", required=True)
    a = sub.add_parser("pack")
    a.add_argument("kind")
    a.add_argument("model_dir", type=Path)
    a.add_argument("w32", type=Path)
    a.add_argument("w16", type=Path)
    r = sub.add_parser("restamp")
    r.add_argument("weights_dir", type=Path)
    b = sub.add_parser("summary")
    b.add_argument("out", type=Path)
    b.add_argument("--wall-seconds", type=float, required=True)
    args = p.parse_args(argv)
    if args.cmd == "pack":
        pack(args.kind, args.model_dir, args.w32, args.w16)
    elif args.cmd == "restamp":
        for path in restamp(args.weights_dir):
            print(f"restamped {path}")
    else:
        summary(args.out, args.wall_seconds)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
