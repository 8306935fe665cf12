"""``radar-repr export-onnx KIND``: an encoder as ONNX (input: network features; outputs mean,
std)."""

from __future__ import annotations

import argparse

from radar_repr_ros.models.paths import KINDS


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "export-onnx",
        help="export an encoder to ONNX (TensorRT on a Jetson)",
        description="Export the encoder of KIND (shipped weights unless --encoder) to ONNX, "
        "opset 17, dynamic batch. Input: the network features of radar_repr_ros.models.inputs "
        "(scaled map (N,1,R,C) or chirp features (N,2,V,S)); outputs: mean and std (N,32). "
        "Checked against torch with onnxruntime when it is installed.",
    )
    p.add_argument("kind", choices=KINDS, help="model kind")
    p.add_argument("--encoder", default=None, help="encoder weights (default: the shipped one)")
    p.add_argument(
        "--out",
        default=None,
        help="ONNX file, .onnx (default <kind>_encoder.onnx); an existing file "
        "is refused unless --overwrite",
    )
    p.add_argument(
        "--overwrite", action="store_true", help="replace an existing --out file (atomically)"
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from radar_repr_ros.models.export import export_onnx, onnx_max_error
    from radar_repr_ros.models.inference import load_encoder
    from radar_repr_ros.outputs import check_output_file

    out = check_output_file(
        args.out or f"{args.kind}_encoder.onnx", ".onnx", overwrite=args.overwrite
    )
    enc = load_encoder(args.kind, args.encoder)
    out = export_onnx(enc, out, overwrite=args.overwrite)
    err = onnx_max_error(enc, out, np.random.default_rng(0))
    check = (
        "onnxruntime not installed" if err is None else f"max |onnxruntime - torch| = {err:.2e}"
    )
    print(f"wrote {out} ({out.stat().st_size / 1e6:.1f} MB); {check}")
    return 0
