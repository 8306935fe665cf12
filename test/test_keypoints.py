"""The keypoint bottleneck (``--keypoints K``): a spatial soft-argmax in the encoder puts the RA
map's strongest point into the latent, a renderer in the RA decoder draws it back.

Positions are checked against hand-placed cells: normalised coordinate ``c`` of an axis of ``n``
bins is bin ``(c + 1) / 2 x (n - 1)``."""

import json

import numpy as np
import pytest
import torch

from radar_repr_ros.cli.main import main
from radar_repr_ros.config import RadarConfig
from radar_repr_ros.models import WeightsError, load_encoder
from radar_repr_ros.models.inference import load_vae
from radar_repr_ros.models.networks import (
    KeypointRenderer,
    build_encoder,
    build_vae,
    check_architecture,
)
from radar_repr_ros.models.testing import tiny_weights
from radar_repr_ros.models.weights import read_weights, save_weights

TABLE_I = RadarConfig()
TINY = RadarConfig(num_samples=32, num_chirps=16, num_angle_bins=16)
KEYPOINT = {"keypoints": 1, "gate_m": 0.3}


def _bins(coords: torch.Tensor, shape) -> tuple[float, float]:
    r, a = shape
    c = coords.detach().numpy().ravel()
    return (c[0] + 1) / 2 * (r - 1), (c[1] + 1) / 2 * (a - 1)


def _reflector_map() -> torch.Tensor:
    """(1, 1, 256, 128) scaled RA map: floor 0.05, the reflector's range ridge at bin 60 (0.35),
    its 5 x 9 peak (0.75) centred on range bin 60, angle bin 44, and the TX-RX leakage (0.95)
    at range bin 2, below the 0.3 m gate (bin ceil(0.3 / 0.0731) = 5)."""
    x = torch.full((1, 1, 256, 128), 0.05)
    x[0, 0, 60, :] = 0.35
    x[0, 0, 58:63, 40:49] = 0.75
    x[0, 0, 2, 60:68] = 0.95
    return x


def test_the_keypoint_starts_on_the_reflector_and_the_gate_keeps_it_off_the_leakage():
    torch.manual_seed(0)
    x = _reflector_map()
    enc = build_encoder("ra", TABLE_I, architecture=KEYPOINT)
    mean, std = enc(x)
    assert mean.shape == (1, 32) and std.shape == (1, 32)
    r, a = _bins(enc.keypoints(x), (256, 128))
    assert abs(r - 60) < 0.5 and abs(a - 44) < 0.5, (r, a)
    # the last two latent means are the keypoint
    np.testing.assert_allclose(mean[0, -2:].detach().numpy(), enc.keypoints(x)[0].detach().numpy())
    # without the gate the brighter leakage wins: the gate is what keeps the keypoint at 60
    ungated = build_encoder("ra", TABLE_I, architecture={"keypoints": 1, "gate_m": 0.0})
    r0, _a0 = _bins(ungated.keypoints(x), (256, 128))
    assert r0 < 10, r0


def test_a_second_keypoint_finds_the_reflector_behind_a_brighter_floor_echo():
    """The floor echo (0.85, range bin 12 = 0.88 m, every angle) outshines the reflector: the
    first keypoint takes the floor, the second, kept 0.25 m (3.4 bins) away in range, the
    reflector at (60, 44).  Without the separation both would sit on the floor."""
    torch.manual_seed(0)
    x = _reflector_map()
    x[0, 0, 12, :] = 0.85
    enc = build_encoder("ra", TABLE_I, architecture={"keypoints": 2, "gate_m": 0.3})
    c = enc.keypoints(x)
    r0, _a0 = _bins(c[:, :2], (256, 128))
    r1, a1 = _bins(c[:, 2:], (256, 128))
    # the soft-argmax leaks: the reflector's 45 cells, e^-3 weaker each, pull the first
    # keypoint 45 e^-3 / 128 x 48 = 0.8 bins its way
    assert abs(r0 - 12.8) < 0.2, r0
    assert abs(r1 - 60) < 0.5 and abs(a1 - 44) < 0.5, (r1, a1)
    enc.keypoints.separation = 0.0
    r1_same, _ = _bins(enc.keypoints(x)[:, 2:], (256, 128))
    assert abs(r1_same - 12.8) < 0.2, r1_same


def test_the_renderer_draws_a_blob_where_the_latent_says():
    torch.manual_seed(0)
    render = KeypointRenderer(1, (32, 16))
    z = torch.zeros(1, 32)
    z[0, -2] = -1 + 2 * 10 / 31  # range bin 10
    z[0, -1] = -1 + 2 * 5 / 15  # angle bin 5
    img = render(z)[0, 0].detach().numpy()
    assert np.unravel_index(img.argmax(), img.shape) == (10, 5)
    # its initial height: softplus(bias) = 2 logit units; one range bin off: exp(-1 / (2 1.2^2))
    assert img[10, 5] == pytest.approx(2.0, rel=1e-5)
    assert img[11, 5] == pytest.approx(2.0 * np.exp(-0.5 / 1.2**2), rel=1e-4)


def test_a_keypoint_vae_decodes_its_peak_at_the_keypoint():
    torch.manual_seed(0)
    vae = build_vae("rd_ra", TABLE_I, architecture=KEYPOINT).eval()
    x = torch.cat([torch.full((1, 1, 256, 128), 0.05), _reflector_map()], dim=1)
    with torch.no_grad():
        out, mean, _std = vae(x, sample=False)
    assert set(out) == {"rd", "ra"} and vae.decoders["rd"].renderer is None
    # untrained, the decoder's own output is near-flat: the drawn keypoint is the peak
    ra = out["ra"][0, 0].numpy()
    assert np.unravel_index(ra.argmax(), ra.shape) == (60, 44)
    paper = build_vae("rd_ra", TABLE_I).eval()
    with torch.no_grad():
        ra0 = paper(x, sample=False)[0]["ra"][0, 0].numpy()
    assert np.unravel_index(ra0.argmax(), ra0.shape) != (60, 44)


def test_architecture_options_are_checked():
    assert check_architecture("rd_ra", None) == {"keypoints": 0}
    assert check_architecture("ra", {"keypoints": 2, "gate_m": 0.3}) == {
        "keypoints": 2,
        "gate_m": 0.3,
    }
    for kind, arch, match in (
        ("rd", {"keypoints": 1}, "need the RA map"),
        ("chirp", {"keypoints": 1}, "need the RA map"),
        ("ra", {"keypoints": -1}, "integer"),
        ("ra", {"keypoints": 1.5}, "integer"),
        ("ra", {"keypoints": 1, "gate_m": float("nan")}, "gate_m"),
        ("ra", {"keypoints": 1, "colour": "red"}, "unknown"),
    ):
        with pytest.raises(ValueError, match=match):
            check_architecture(kind, arch)


def test_train_refuses_keypoints_without_an_ra_input(tmp_path, capsys):
    rc = main(
        ["train", "rd", str(tmp_path / "bag"), "--out", str(tmp_path / "o"), "--keypoints", "1"]
    )
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "need the RA map" in err[0], err


def test_keypoint_weights_round_trip_and_export_to_onnx(tmp_path):
    enc_path, _ = tiny_weights(tmp_path, "rd_ra", TINY, architecture=KEYPOINT)
    enc = load_encoder("rd_ra", enc_path, config=TINY)
    assert enc.meta["architecture"] == KEYPOINT and enc.net.keypoints is not None
    x = np.random.default_rng(0).uniform(0, 0.2, (3, 2, 32, 16)).astype(np.float32)
    x[1, 1, 20, 3] = 0.9
    mean, _std = enc.encode_inputs(x)
    r, a = _bins(torch.from_numpy(mean[1, -2:]), (32, 16))
    assert abs(r - 20) < 1 and abs(a - 3) < 1, (r, a)

    out = tmp_path / "rd_ra.onnx"
    assert main(["export-onnx", "rd_ra", "--encoder", str(enc_path), "--out", str(out)]) == 0
    from radar_repr_ros.models.export import onnx_max_error

    err = onnx_max_error(enc, out, np.random.default_rng(1), batch=3)
    assert err is not None and err < 1e-4


def test_weights_with_an_unusable_architecture_are_refused(tmp_path):
    enc_path, _ = tiny_weights(tmp_path, "rd_ra", TINY, architecture=KEYPOINT)
    tensors, meta = read_weights(enc_path, kind="rd_ra", part="encoder")
    bad = tmp_path / "bad.safetensors"
    save_weights(bad, tensors, {**meta, "architecture": {"keypoints": 99}})
    with pytest.raises(WeightsError, match="architecture"):
        load_encoder("rd_ra", bad)
    # the paper's network cannot load keypoint tensors: a clear name mismatch, not a crash
    save_weights(bad, tensors, {k: v for k, v in meta.items() if k != "architecture"})
    with pytest.raises(WeightsError, match="keypoints"):
        load_encoder("rd_ra", bad)


def test_training_with_keypoints_records_them_and_the_vae_reloads(tmp_path):
    from radar_repr_ros.models.train import TrainOptions, train_vae

    cfg = tmp_path / "tiny.json"
    cfg.write_text(json.dumps(TINY.to_dict()))
    bag = tmp_path / "target"
    args = ["simulate", "--scenario", "target", "--frames", "12", "--seed", "5"]
    assert main(args + ["--config", str(cfg), "--out", str(bag), "--quiet"]) == 0
    opts = TrainOptions(
        epochs=5,
        batch_size=4,
        lr=1e-3,
        max_steps=6,
        progress=False,
        patience=100,
        peak_weight=30.0,
        architecture=KEYPOINT,
    )
    out = tmp_path / "model"
    train_vae("rd_ra", [bag], out, opts, cache_dir=tmp_path / "cache")
    enc = load_encoder("rd_ra", out / "rd_ra_encoder.safetensors", config=TINY)
    assert enc.meta["architecture"] == KEYPOINT
    vae, meta = load_vae("rd_ra", out / "rd_ra_vae.safetensors")
    assert meta["architecture"] == KEYPOINT and vae.decoders["ra"].renderer is not None


def test_the_keypoint_readout_uses_the_radars_own_bins():
    """scripts/latent_probes.py reads a position from the latent without fitting: range bin 60
    is 60 x 0.0731 m; angle bin 64 (the centre of 128) is 0 rad, bin 96 is 32 x pi/128 = pi/4."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "scripts" / "latent_probes.py"
    spec = importlib.util.spec_from_file_location("latent_probes", path)
    probes = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(probes)
    z = np.zeros((2, 32))
    z[:, -2] = -1 + 2 * np.array([60, 10]) / 255
    z[:, -1] = -1 + 2 * np.array([64, 96]) / 127
    dist = probes.keypoint_readout(z, "target_distance", 1, TABLE_I)
    angle = probes.keypoint_readout(z, "target_angle", 1, TABLE_I)
    np.testing.assert_allclose(
        dist, [60 * TABLE_I.range_resolution_m, 10 * TABLE_I.range_resolution_m]
    )
    np.testing.assert_allclose(angle, [0.0, np.pi / 4], atol=1e-12)
    # the probes on a latent that holds the label linearly: the linear probe is exact
    rng = np.random.default_rng(0)
    zt = rng.normal(size=(200, 32))
    y = 2.0 * zt[:, 3] - zt[:, 7] + 0.5
    pred = probes.linear_probe(zt[:150], y[:150], zt[150:], ridge=1e-9)
    np.testing.assert_allclose(pred, y[150:], atol=1e-6)
    knn = probes.knn_probe(zt[:150], y[:150], zt[:5], k=1)
    np.testing.assert_allclose(knn, y[:5])
