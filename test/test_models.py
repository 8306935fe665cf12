"""Learned models (issue: VAEs, GECO, heads, weights, ONNX, DDP), on tiny configs and tiny bags.

The tiny config (32 range bins, 16 chirps, 16 angle bins) runs the paper's exact layer stack;
only the map sizes shrink, so every test stays within seconds on 2 cores."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest
import torch
from helpers.process import modules_loaded

from radar_repr_ros.cli.main import main
from radar_repr_ros.config import RadarConfig
from radar_repr_ros.models import WeightsError, load_encoder, load_heads
from radar_repr_ros.models.cache import build_cache
from radar_repr_ros.models.geco import GECO
from radar_repr_ros.models.heads import contiguous_split, fit_head, validation_split
from radar_repr_ros.models.inference import LearnedEstimator, tensors_id
from radar_repr_ros.models.networks import build_vae, kl_per_dim, shapes_for
from radar_repr_ros.models.testing import tiny_weights
from radar_repr_ros.models.train import TrainOptions, train_vae
from radar_repr_ros.models.weights import read_weights, save_weights
from radar_repr_ros.tasks.estimators import Estimator

TINY = RadarConfig(num_samples=32, num_chirps=16, num_angle_bins=16)
KINDS = ("rd", "ra", "chirp", "chirp_fft", "rd_ra")


@pytest.fixture(scope="module")
def tiny_bags(tmp_path_factory):
    root = tmp_path_factory.mktemp("models")
    cfg = root / "tiny.json"
    cfg.write_text(json.dumps(TINY.to_dict()))
    bags = {}
    for scenario, frames in (("aisles", 30), ("wall", 12)):
        bags[scenario] = root / scenario
        assert (
            main(
                [
                    "simulate",
                    "--scenario",
                    scenario,
                    "--frames",
                    str(frames),
                    "--seed",
                    "4",
                    "--config",
                    str(cfg),
                    "--out",
                    str(bags[scenario]),
                    "--quiet",
                ]
            )
            == 0
        )
    bags["cache"] = root / "cache"
    return bags


def test_paper_architecture_on_table_i():
    cfg = RadarConfig()
    vae = build_vae("rd", cfg)
    convs = [m for m in vae.encoder.modules() if isinstance(m, torch.nn.Conv2d)]
    assert [c.out_channels for c in convs] == [16, 16, 32, 32] and all(
        c.kernel_size == (3, 3) for c in convs
    )
    lin = [m for m in vae.encoder.modules() if isinstance(m, torch.nn.Linear)]
    assert [(m.in_features, m.out_features) for m in lin] == [(4096, 1024), (1024, 64)]
    dec = vae.decoders["rd"]
    dconv = [m for m in dec.modules() if isinstance(m, torch.nn.Conv2d)]
    assert [c.out_channels for c in dconv] == [32, 32, 16, 16, 1]
    assert all(c.stride == (1, 1) and c.padding == (1, 1) for c in dconv)
    assert [m.out_features for m in dec.modules() if isinstance(m, torch.nn.Linear)] == [
        1024,
        4096,
    ]
    chirp = build_vae("chirp", cfg)
    cconv = [m.out_channels for m in chirp.encoder.modules() if isinstance(m, torch.nn.Conv2d)]
    assert cconv == [512, 512, 32] and sorted(chirp.decoders) == ["ra", "rd"]
    assert shapes_for("chirp", cfg)["input"] == (
        2,
        8,
        256,
    )  # TX1 + TX2 first chirps: 8 elements x 256
    with torch.no_grad():
        rec, mean, std = vae(torch.rand(2, 1, 256, 128))
        ra_rec, _, _ = build_vae("ra", cfg)(torch.rand(1, 1, 256, 128))
    assert (
        rec["rd"].shape == (2, 1, 256, 128)
        and mean.shape == std.shape == (2, 32)
        and bool((std > 0).all())
    )
    assert float(ra_rec["ra"].min()) >= 0 and float(ra_rec["ra"].max()) <= 1  # RA: sigmoid output


def test_kl_per_dim_hand_values():
    # KL(N(m, s^2) || N(0, 1)) = (m^2 + s^2 - 1)/2 - ln s:
    # 0 at (0, 1); 0.5 at (1, 1); ln2 - 3/8 at (0, 1/2)
    kl = kl_per_dim(torch.tensor([0.0, 1.0, 0.0]), torch.tensor([1.0, 1.0, 0.5]))
    np.testing.assert_allclose(kl.numpy(), [0.0, 0.5, np.log(2) - 0.375], atol=1e-6)


def test_geco_moves_lambda_the_right_way():
    g = GECO(kappa=0.01, speed=0.5, lam=1.0)
    for _ in range(5):
        g.update(0.05)  # reconstruction worse than the tolerance: more weight on it
    assert g.lam > 1.0
    up = g.lam
    for _ in range(200):
        g.update(0.001)  # constraint satisfied: lambda relaxes
    assert g.lam < up
    g2 = GECO(kappa=0.01, speed=10.0, lam=1.0, lam_max=5.0)
    for _ in range(100):
        g2.update(1.0)
    assert g2.lam == 5.0  # bounded
    with pytest.raises(ValueError):
        GECO(kappa=0.0)


@pytest.mark.slow
def test_vae_lowers_its_reconstruction_loss(tiny_bags, tmp_path):
    out = tmp_path / "train"
    opts = TrainOptions(
        epochs=20, batch_size=8, lr=1e-3, max_steps=18, progress=False, patience=100
    )
    s = train_vae("rd", [tiny_bags["aisles"]], out, opts, cache_dir=tiny_bags["cache"])
    import csv

    rows = list(csv.DictReader(open(out / "metrics.csv")))
    mse = np.array([float(r["mse"]) for r in rows])
    assert len(rows) == 18 and s["steps"] == 18
    assert mse[-3:].mean() < 0.7 * mse[:2].mean(), mse
    assert {"loss", "kl", "lambda"} <= set(rows[0]) and (out / "curves.png").stat().st_size > 5000
    enc = load_encoder("rd", out / "rd_encoder.safetensors", config=TINY)
    assert enc.meta["training"]["scenarios"] == ["aisles"] and enc.meta["code_revision"]
    # resume continues from the checkpoint, not from scratch
    s2 = train_vae(
        "rd",
        [tiny_bags["aisles"]],
        out,
        TrainOptions(epochs=20, batch_size=8, lr=1e-3, max_steps=21, progress=False, resume=True),
        cache_dir=tiny_bags["cache"],
    )
    assert s2["steps"] == 21


def test_peak_weights_count_what_stands_above_its_range_row():
    """A row (0.1, 0.1, 0.1, 0.9): median 0.1, so weights 1, 1, 1, 1 + 10 x 0.8 = 9 before the
    normalisation to mean 1 (sum 12 over 4 cells: / 3); a flat row gets weight 1 everywhere."""
    from radar_repr_ros.models.train import peak_weights, recon_error

    t = torch.tensor([[[[0.1, 0.1, 0.1, 0.9], [0.3, 0.3, 0.3, 0.3]]]])
    w = peak_weights(t, 10.0)
    # two rows: raw weights (1, 1, 1, 9) and (1, 1, 1, 1), mean 16 / 8 = 2
    np.testing.assert_allclose(w[0, 0].numpy(), [[0.5, 0.5, 0.5, 4.5], [0.5, 0.5, 0.5, 0.5]])
    # dropping the peak (reconstructing 0.1 there) costs 4.5 x 0.64 / 8 weighted, 0.64 / 8 plain
    recon = t.clone()
    recon[0, 0, 0, 3] = 0.1
    assert float(recon_error(recon, t, 10.0)) == pytest.approx(4.5 * 0.64 / 8)
    assert float(recon_error(recon, t, 0.0)) == pytest.approx(0.64 / 8)


def test_rd_ra_stacks_both_maps_and_learns_with_the_peak_weight(tiny_bags, tmp_path):
    """The rd_ra input is the RD map in channel 0 and the RA map in channel 1, each scaled as
    the single-map kinds scale it; a short training with the peak weight lowers its
    objective, reconstructs both maps and records the weight in the metadata."""
    import csv

    from radar_repr_ros.models.inputs import default_params, encoder_input

    params = default_params("rd_ra", TINY)
    rng = np.random.default_rng(2)
    rd = rng.rayleigh(30.0, (2, TINY.num_samples, TINY.num_chirps))
    ra = rng.rayleigh(900.0, (2, TINY.num_samples, TINY.num_angle_bins))
    x = encoder_input("rd_ra", params, rd=rd, ra=ra)
    assert x.shape == (2, 2, TINY.num_samples, TINY.num_chirps)
    np.testing.assert_array_equal(x[:, 0], encoder_input("rd", params, rd=rd)[:, 0])
    np.testing.assert_array_equal(x[:, 1], encoder_input("ra", params, ra=ra)[:, 0])
    with pytest.raises(ValueError, match="num_chirps == num_angle_bins"):
        shapes_for("rd_ra", TINY.replace(num_angle_bins=32))

    out = tmp_path / "rd_ra"
    opts = TrainOptions(
        epochs=20,
        batch_size=8,
        lr=1e-3,
        max_steps=18,
        progress=False,
        patience=100,
        peak_weight=20.0,
    )
    train_vae("rd_ra", [tiny_bags["aisles"]], out, opts, cache_dir=tiny_bags["cache"])
    rows = list(csv.DictReader(open(out / "metrics.csv")))
    mse = np.array([float(r["mse"]) for r in rows])
    assert mse[-3:].mean() < 0.7 * mse[:2].mean(), mse
    enc = load_encoder("rd_ra", out / "rd_ra_encoder.safetensors", config=TINY)
    assert enc.meta["training"]["peak_weight"] == 20.0 and enc.needs == {"rd", "ra"}


def test_cache_is_built_once_and_matches_the_dsp(tiny_bags):
    from radar_repr_ros.bag.reader import RadarBagReader
    from radar_repr_ros.dsp import RadarDSP, default_scaling

    a = build_cache(tiny_bags["wall"], tiny_bags["cache"])
    mtime = (a.root / "rd.npy").stat().st_mtime_ns
    b = build_cache(tiny_bags["wall"], tiny_bags["cache"])
    assert a.root == b.root and (b.root / "rd.npy").stat().st_mtime_ns == mtime and len(a) == 12
    with RadarBagReader(tiny_bags["wall"]) as r:
        cube = next(r.iter_frames())[1]
    rd, ra = RadarDSP(TINY).maps(cube)
    np.testing.assert_allclose(a.rd[0], default_scaling("rd", TINY).apply(rd), atol=1e-3)
    np.testing.assert_allclose(a.ra[0], default_scaling("ra", TINY).apply(ra), atol=1e-3)
    np.testing.assert_array_equal(a.pair[0], cube[0])
    assert a.meta["tasks"] == ["distance", "velocity"] and a.truth["distance_valid"].any()


def test_heads_beat_a_constant_on_a_latent_carrying_the_signal():
    rng = np.random.default_rng(0)
    n = 600
    y = np.cumsum(rng.normal(0, 0.2, n)) + 3.0  # a slowly varying target (like a distance)
    z = rng.normal(0, 1, (n, 32)).astype(np.float32)
    z[:, 5] = y + rng.normal(0, 0.05, n)  # one latent dim carries it
    test = contiguous_split([n], seed=1)
    val = validation_split([n], test, seed=1)
    fr = fit_head(z, y, val, test=test, epochs=60, seed=0)
    assert fr.test_rmse < 0.5 * fr.constant_test_rmse, (fr.test_rmse, fr.constant_test_rmse)
    assert fr.n_train + fr.n_val + fr.n_test == n and fr.val_rmse < 0.5 * fr.constant_test_rmse


def test_the_test_split_plays_no_part_in_choosing_the_epoch():
    """Issue 29: fit_head kept the epoch of the lowest RMSE on the paper's test segments, which
    protocols then scored.  Now the epoch is chosen on validation segments: labels of the test
    frames wrecked (+-50 m) change neither the chosen epoch nor a single weight.  (Before, the
    third argument was the test mask and the choice followed it.)"""
    rng = np.random.default_rng(1)
    n = 400
    y = np.cumsum(rng.normal(0, 0.2, n)) + 3.0
    z = rng.normal(0, 1, (n, 32)).astype(np.float32)
    z[:, 3] = y + rng.normal(0, 0.3, n)
    test = contiguous_split([n], seed=2)
    val = validation_split([n], test, seed=2)
    assert val.any() and not (val & test).any()
    wrecked = y.copy()
    wrecked[test] += rng.choice([-50.0, 50.0], int(test.sum()))
    a = fit_head(z, y, val, test=test, epochs=40, seed=0, eval_every=1)
    b = fit_head(z, wrecked, val, test=test, epochs=40, seed=0, eval_every=1)
    assert a.best_epoch == b.best_epoch and a.val_rmse == b.val_rmse
    for (k, va), vb in zip(a.head.state_dict().items(), b.head.state_dict().values(), strict=True):
        assert torch.equal(va, vb), k
    assert b.test_rmse > 10 * a.test_rmse  # the wrecked labels are only seen in the score
    with pytest.raises(ValueError, match="disjoint"):
        fit_head(z, y, test, test=test)


def test_validation_segments_are_whole_seeded_and_never_test():
    frames = [300, 150, 40]
    test = contiguous_split(frames, seed=3)
    val = validation_split(frames, test, seed=3)
    assert not (val & test).any()
    assert np.array_equal(val, validation_split(frames, test, seed=3))
    first = val[:300].reshape(12, 25)
    assert all(row.all() or not row.any() for row in first)
    assert first.all(axis=1).sum() == 2  # round(12 / 6)
    assert val[300:450].reshape(6, 25).all(axis=1).sum() == 1
    # 40 frames = 2 segments: one is test, the other must train: no validation there
    assert not val[450:].any()


def test_fit_head_refuses_when_no_validation_score_is_finite():
    """Issue 33: when every validation RMSE was NaN (a NaN in the latents here) fit_head called
    ``load_state_dict(None)`` (a TypeError from torch), and since the validation split it kept
    the last epoch silently: a head that predicts NaN, saved as if fitted.  Now one ValueError
    naming why.  Without validation frames the last epoch is still kept (nothing to choose on)."""
    rng = np.random.default_rng(0)
    n = 60
    z = rng.normal(0, 1, (n, 4)).astype(np.float32)
    y = rng.normal(3.0, 0.5, n)
    val, test = np.zeros(n, bool), np.zeros(n, bool)
    val[30:45], test[45:] = True, True
    bad = z.copy()
    bad[3, 1] = np.nan  # a training frame: the standardization, hence every prediction, is NaN
    with pytest.raises(ValueError, match="validation RMSE was not finite at any evaluation"):
        fit_head(bad, y, val, test=test, epochs=10, seed=0)
    fr = fit_head(z, y, np.zeros(n, bool), test=test, epochs=7, seed=0)  # no validation frame
    assert fr.best_epoch == 7 and np.isfinite(fr.test_rmse) and fr.n_val == 0


def test_split_is_contiguous_seeded_and_one_sixth():
    m = contiguous_split([300, 150], seed=3)
    assert m.shape == (450,) and np.array_equal(m, contiguous_split([300, 150], seed=3))
    assert not np.array_equal(m, contiguous_split([300, 150], seed=4))
    assert abs(m.mean() - 1 / 6) < 0.05
    first = m[:300].reshape(12, 25)  # whole 25-frame segments go to test
    assert all(row.all() or not row.any() for row in first)


@pytest.mark.parametrize("kind", KINDS)
def test_save_load_round_trip_is_bit_exact(kind, tmp_path):
    enc_path, heads_path = tiny_weights(tmp_path, kind, TINY)
    raw, meta = read_weights(enc_path, kind=kind, part="encoder")
    enc = load_encoder(kind, enc_path, config=TINY)
    for name, t in enc.net.state_dict().items():
        assert torch.equal(t, raw[name])
    assert tensors_id(enc.net.state_dict()) == meta["weights_id"]
    heads = load_heads(kind, heads_path)
    est = LearnedEstimator(enc, heads)
    assert (
        isinstance(est, Estimator)
        and est.name
        == {
            "rd": "RDVAE",
            "ra": "RAVAE",
            "chirp": "CVAE",
            "chirp_fft": "CVAE+FFT",
            "rd_ra": "RD+RAVAE",
        }[kind]
    )
    x = (
        np.random.default_rng(0)
        .uniform(0, 1, (3,) + shapes_for(kind, TINY)["input"])
        .astype(np.float32)
    )
    m1, s1 = enc.encode_inputs(x)
    again = load_encoder(kind, enc_path)
    m2, s2 = again.encode_inputs(x)
    assert np.array_equal(m1, m2) and np.array_equal(s1, s2)
    p = heads.predict(m1)
    assert set(p) == set(heads.tasks) and all(v.shape == (3,) for v in p.values())


def test_weights_refuse_a_config_whose_maps_differ_and_warn_for_simulator_fields(tmp_path):
    """Issue 29: a noise figure changed in the config stopped evaluate ("trained for radar config
    470e3e..."), though the maps' axes are the same.  Now a map field (MAP_FIELDS) refuses,
    naming it; a simulator-only field runs, with one warning per file and config."""
    import dataclasses
    import warnings

    from radar_repr_ros.config import MAP_FIELDS

    enc_path, _ = tiny_weights(tmp_path, "rd", TINY)
    with pytest.raises(WeightsError, match=r"the maps differ \(num_angle_bins 16 -> 32\)"):
        load_encoder("rd", enc_path, config=dataclasses.replace(TINY, num_angle_bins=32))
    noisier = dataclasses.replace(TINY, noise_figure_db=18.0, tx_power_dbm=10.0)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        enc = load_encoder("rd", enc_path, config=noisier)
        load_encoder("rd", enc_path, config=noisier)  # the same file and config: no repeat
    texts = [str(w.message) for w in caught]
    assert len(texts) == 1, texts
    assert "noise_figure_db 15.0 -> 18.0" in texts[0] and "tx_power_dbm 12.0 -> 10.0" in texts[0]
    assert enc.meta["config_hash"] != ""  # loaded, usable
    assert "noise_figure_db" not in MAP_FIELDS and "num_samples" in MAP_FIELDS


def test_bad_weights_fail_cleanly(tmp_path, capsys):
    enc_path, heads_path = tiny_weights(tmp_path, "rd", TINY)
    with pytest.raises(WeightsError, match="holds kind 'rd', expected 'ra'"):
        load_encoder("ra", enc_path)
    with pytest.raises(WeightsError, match="holds part 'heads'"):
        load_encoder("rd", heads_path)
    with pytest.raises(WeightsError, match="trained for radar config"):
        load_encoder("rd", enc_path, config=RadarConfig())
    trunc = tmp_path / "trunc.safetensors"
    trunc.write_bytes(enc_path.read_bytes()[:1000])
    with pytest.raises(WeightsError, match="not a readable safetensors"):
        load_encoder("rd", trunc)
    tensors, meta = read_weights(enc_path)
    key = next(k for k in tensors if k.endswith("fc.1.weight"))
    tensors[key] = tensors[key][:, :-1].contiguous()
    bad = save_weights(tmp_path / "shape.safetensors", tensors, meta)
    with pytest.raises(WeightsError, match="has shape"):
        load_encoder("rd", bad)
    other = tiny_weights(tmp_path / "other", "rd", TINY, seed=1)[0]
    with pytest.raises(WeightsError, match="were fitted on encoder"):
        LearnedEstimator(load_encoder("rd", other), load_heads("rd", heads_path))
    # and the CLI turns each into one line, exit 2
    rc = main(["export-onnx", "rd", "--encoder", str(trunc), "--out", str(tmp_path / "x.onnx")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and err[0].startswith("radar-repr: error: weights file")


def test_fp16_storage_widens_on_load(tmp_path):
    p32, _ = tiny_weights(tmp_path / "a", "ra", TINY)
    p16, _ = tiny_weights(tmp_path / "b", "ra", TINY, fp16=True)
    assert p16.stat().st_size < 0.6 * p32.stat().st_size
    a, b = load_encoder("ra", p32), load_encoder("ra", p16)
    for name, t in a.net.state_dict().items():
        assert b.net.state_dict()[name].dtype == torch.float32
        torch.testing.assert_close(b.net.state_dict()[name], t, rtol=1e-3, atol=1e-4)


@pytest.mark.parametrize("kind", ("rd", "chirp"))
def test_onnx_export_matches_torch(kind, tmp_path, capsys):
    enc_path, _ = tiny_weights(tmp_path, kind, TINY)
    out = tmp_path / f"{kind}.onnx"
    assert main(["export-onnx", kind, "--encoder", str(enc_path), "--out", str(out)]) == 0
    from radar_repr_ros.models.export import onnx_max_error

    err = onnx_max_error(load_encoder(kind, enc_path), out, np.random.default_rng(1), batch=3)
    assert err is not None and err < 1e-4


@pytest.mark.compile
def test_learned_estimator_through_evaluate(tiny_bags, tmp_path, capsys):
    wdir = tmp_path / "w"
    tiny_weights(wdir, "chirp_fft", TINY)
    out = tmp_path / "rep"
    assert (
        main(
            [
                "evaluate",
                str(tiny_bags["wall"]),
                "--weights-dir",
                str(wdir),
                "--out",
                str(out),
                "--quiet",
            ]
        )
        == 0
    )
    res = json.loads((out / "results.json").read_text())["results"]
    assert list(res) == ["radar", "CVAE+FFT"] and res["CVAE+FFT"]["distance"]["count"] > 0


@pytest.mark.slow
def test_ddp_two_cpu_processes_hold_identical_weights(tiny_bags, tmp_path):
    build_cache(tiny_bags["aisles"], tiny_bags["cache"])  # both ranks then open the same entry
    out = tmp_path / "ddp"
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    cmd = [
        sys.executable,
        "-m",
        "torch.distributed.run",
        "--nproc_per_node",
        "2",
        "--master_port",
        "29517",
        "-m",
        "radar_repr_ros.cli.main",
        "train",
        "rd",
        str(tiny_bags["aisles"]),
        "--out",
        str(out),
        "--epochs",
        "1",
        "--batch-size",
        "4",
        "--lr",
        "1e-3",
        "--device",
        "cpu",
        "--threads",
        "1",
        "--cache",
        str(tiny_bags["cache"]),
        "--quiet",
    ]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300, env=env)
    assert proc.returncode == 0, proc.stderr[-2000:]
    summary = json.loads((out / "metrics.json").read_text())
    ids = summary["rank_state_ids"]
    assert summary["world_size"] == 2 and len(ids) == 2 and ids[0] == ids[1]
    # the steps changed the weights (identical, not merely untouched)
    torch.manual_seed(0)
    assert tensors_id(build_vae("rd", TINY).state_dict()) != ids[0]


def test_fit_heads_refuses_a_bag_too_short_for_the_split(tiny_bags, tmp_path, capsys):
    """12 wall frames are fewer than one 25-frame segment: no test split, so no honest test
    RMSE."""
    enc, _heads = tiny_weights(tmp_path / "w", "rd", TINY)
    rc = main(
        [
            "fit-heads",
            "rd",
            str(tiny_bags["wall"]),
            "--encoder",
            str(enc),
            "--out",
            str(tmp_path / "h.safetensors"),
            "--epochs",
            "2",
            "--cache",
            str(tiny_bags["cache"]),
            "--quiet",
        ]
    )
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1
    assert err[0].startswith("radar-repr: error: distance:") and "0 test frames" in err[0]
    assert not (tmp_path / "h.safetensors").exists()


def test_peak_figures_find_a_kept_peak_and_miss_a_dropped_one():
    """A map with one peak at (10, 5) beyond a 3-bin gate (and a stronger leak at bin 1, inside
    the gate): a reconstruction with the peak one range bin and two angle bins off is a hit, a
    flat one is a miss; the input at the peak and the floor are read back."""
    from radar_repr_ros.models.peaks import peak_cells, peak_figures

    maps = np.full((2, 20, 16), 0.05, np.float32)
    maps[:, 10, 5] = 0.8
    maps[:, 1, 0] = 0.99  # inside the gate: ignored
    np.testing.assert_array_equal(peak_cells(maps, first_bin=3), [[10, 5], [10, 5]])
    kept = np.full_like(maps, 0.05)
    kept[0, 11, 7] = 0.6  # 1 range bin, 2 angle bins off: a hit
    kept[1, 12, 5] = 0.6  # 2 range bins off: a miss
    fig = peak_figures(maps, kept, first_bin=3)
    assert fig.hit_rate == 0.5 and fig.peak_input == pytest.approx(0.8)
    assert fig.floor == pytest.approx(0.05) and fig.peak_recon == pytest.approx(0.05)
    with pytest.raises(ValueError, match="differ"):
        peak_figures(maps, kept[:, :10], first_bin=3)


@pytest.mark.parametrize("kind", ["rd", "rd_ra"])
def test_the_numpy_heads_give_the_torch_heads_numbers(kind, tmp_path):
    """Inference runs the heads in numpy (no torch in the task node); training keeps torch's
    TaskHead.  Both are the same function of the same tensors: within float32 rounding."""
    from radar_repr_ros.models.heads import HeadSet

    _enc, heads_path = tiny_weights(tmp_path, kind, TINY)
    heads = load_heads(kind, heads_path)
    tensors, meta = read_weights(heads_path, kind=kind, part="heads")
    net = HeadSet(meta["tasks"], int(meta["latent"]))
    net.load_state_dict(tensors)
    z = np.random.default_rng(4).normal(size=(16, int(meta["latent"]))).astype(np.float32)
    with torch.no_grad():
        want = {t: v.double().numpy() for t, v in net.eval()(torch.from_numpy(z)).items()}
    got = heads.predict(z)
    assert set(got) == set(want) == set(heads.tasks)
    for task in heads.tasks:
        scale = max(1.0, float(np.abs(want[task]).max()))
        np.testing.assert_allclose(got[task], want[task], rtol=0, atol=2e-6 * scale)
        assert np.ptp(got[task]) > 1e-3  # the latents move the estimate: not a constant
    # one latent at a time: the numbers do not depend on how many come together
    assert all(np.array_equal(heads.predict(z[3:4])[t], got[t][3:4]) for t in heads.tasks)


def test_the_task_node_and_its_heads_load_without_torch(tmp_path):
    _enc, heads_path = tiny_weights(tmp_path, "rd", TINY)
    code = (
        "import radar_repr_ros.nodes.task_node; from radar_repr_ros.models import "
        f"load_heads; h = load_heads('rd', {str(heads_path)!r}); "
        "import numpy as np; h.predict(np.zeros((1, 32), np.float32))"
    )
    assert modules_loaded(code) == []


@pytest.mark.parametrize("kind", ("rd_ra", "chirp"))
def test_the_onnx_runtime_encoder_gives_the_torch_latents_and_checks_its_metadata(kind, tmp_path):
    """encoder_node's runtime:=onnx: the exported file carries the source weights' metadata
    (kind, radar config, preprocessing, id), so the ONNX encoder preprocesses and checks like
    the torch one, and its latents agree to float32 rounding of a different kernel library."""
    import onnx

    from radar_repr_ros.models.encoder_runtime import load_onnx_encoder

    enc_path, _ = tiny_weights(tmp_path, kind, TINY)
    out = tmp_path / f"{kind}.onnx"
    assert main(["export-onnx", kind, "--encoder", str(enc_path), "--out", str(out)]) == 0
    torch_enc, onnx_enc = load_encoder(kind, enc_path), load_onnx_encoder(kind, out, TINY)
    assert onnx_enc.weights_id == torch_enc.weights_id and onnx_enc.name == torch_enc.name
    assert onnx_enc.params == torch_enc.params
    x = np.random.default_rng(2).uniform(0, 1, (3, *_input_shape(torch_enc))).astype(np.float32)
    (m1, s1), (m2, s2) = torch_enc.encode_inputs(x), onnx_enc.encode_inputs(x)
    np.testing.assert_allclose(m2, m1, atol=1e-4)
    np.testing.assert_allclose(s2, s1, atol=1e-4)
    assert np.ptp(m1) > 1e-3  # the input moves the latent
    with pytest.raises(WeightsError, match="expected 'rd'"):
        load_onnx_encoder("rd", out)
    with pytest.raises(WeightsError, match="trained for radar config"):
        load_onnx_encoder(kind, out, config=RadarConfig())
    bare = onnx.load(str(out))
    del bare.metadata_props[:]
    onnx.save(bare, str(tmp_path / "bare.onnx"))
    with pytest.raises(WeightsError, match="export it with radar-repr export-onnx"):
        load_onnx_encoder(kind, tmp_path / "bare.onnx")
    with pytest.raises(WeightsError, match="does not exist"):
        load_onnx_encoder(kind, tmp_path / "none.onnx")


def _input_shape(encoder) -> tuple[int, ...]:
    from radar_repr_ros.models.inference import config_from_meta
    from radar_repr_ros.models.networks import shapes_for

    return tuple(shapes_for(encoder.kind, config_from_meta(encoder.meta, encoder.path))["input"])


def test_the_onnx_encoder_runs_without_torch(tmp_path):
    enc_path, _ = tiny_weights(tmp_path, "rd", TINY)
    out = tmp_path / "rd.onnx"
    assert main(["export-onnx", "rd", "--encoder", str(enc_path), "--out", str(out)]) == 0
    code = (
        "import numpy as np; import radar_repr_ros.nodes.encoder_node; "
        "from radar_repr_ros.models.encoder_runtime import load_onnx_encoder; "
        f"e = load_onnx_encoder('rd', {str(out)!r}); "
        "shape = e.session.get_inputs()[0].shape[1:]; "
        "e.encode_inputs(np.zeros((1, *shape), np.float32))"
    )
    assert modules_loaded(code) == []
