"""Streaming ``evaluate``: estimators behind one interface, batches that match a one-shot run, and
clean errors on garbage (no evaluable frame, frames out of order), strict JSON (null, not NaN)."""

import json

import numpy as np
import pytest

from radar_repr_ros.bag.reader import RadarBagReader
from radar_repr_ros.cli.main import main
from radar_repr_ros.dsp import range_doppler_azimuth_maps
from radar_repr_ros.tasks.baselines import classical_baselines
from radar_repr_ros.tasks.estimators import ClassicalEstimator, Estimator, FrameBatch
from radar_repr_ros.tasks.evaluate import evaluate_bag, json_safe


@pytest.fixture(scope="module")
def wall_bag(tmp_path_factory):
    path = tmp_path_factory.mktemp("stream") / "wall"
    assert (
        main(
            [
                "simulate",
                "--scenario",
                "wall",
                "--frames",
                "7",
                "--seed",
                "5",
                "--out",
                str(path),
                "--quiet",
            ]
        )
        == 0
    )
    return path


class Constant:
    """A stand-in learned estimator: proves evaluate treats any Estimator like the baseline."""

    name = "const"
    needs = frozenset({"cubes"})

    def estimate(self, batch):
        assert batch.cubes is not None and batch.cubes.shape[0] == len(batch)
        return {"distance": np.full(len(batch), 2.0), "velocity": np.full(len(batch), 0.5)}


def test_classical_estimator_is_an_estimator_and_matches_the_baselines(wall_bag):
    est = ClassicalEstimator()
    assert isinstance(est, Estimator) and est.name == "radar"
    with RadarBagReader(wall_bag) as r:
        stamps, cubes = zip(*list(r.iter_frames()), strict=True)
        cfg = r.config
    rd, ra = range_doppler_azimuth_maps(np.stack(cubes), cfg)
    out = est.estimate(FrameBatch(cfg, np.array(stamps), rd=rd, ra=ra))
    ref = classical_baselines(cfg, rd, ra)
    for task in ("distance", "velocity", "target_distance", "target_angle"):
        np.testing.assert_array_equal(out[task], ref[task])
    with pytest.raises(ValueError, match="needs 'ra'"):
        est.estimate(FrameBatch(cfg, np.array(stamps), rd=rd))


@pytest.mark.compile
def test_batches_of_any_size_give_the_same_estimates(wall_bag):
    a = evaluate_bag(wall_bag, [ClassicalEstimator(), Constant()], batch_frames=3)
    b = evaluate_bag(wall_bag, [ClassicalEstimator(), Constant()], batch_frames=16)
    pool = {}
    try:  # the DSP's second-core worker gives the same numbers, and serves a second bag too
        c = evaluate_bag(
            wall_bag, [ClassicalEstimator(), Constant()], batch_frames=2, workers=2, dsp_pool=pool
        )
        c2 = evaluate_bag(
            wall_bag, [ClassicalEstimator()], batch_frames=2, workers=2, dsp_pool=pool
        )
    finally:
        for dsp in pool.values():
            dsp.close()
    assert len(pool) == 1
    assert list(a.estimates) == ["radar", "const"]
    for m in a.estimates:
        for t in a.tasks:
            np.testing.assert_array_equal(a.estimates[m][t], b.estimates[m][t])
            np.testing.assert_array_equal(a.estimates[m][t], c.estimates[m][t])
    np.testing.assert_array_equal(
        a.estimates["radar"]["distance"], c2.estimates["radar"]["distance"]
    )
    np.testing.assert_array_equal(a.estimates["const"]["distance"], np.full(7, 2.0))
    # the example map is the middle frame (index 3), whatever the batching
    np.testing.assert_array_equal(a.example_maps[0], b.example_maps[0])


def test_no_usable_pose_is_an_error_naming_the_bag_and_reason(wall_bag, monkeypatch):
    with RadarBagReader(wall_bag) as r:
        p_ns, p, q = r.read_poses()
        first_frame = next(r.iter_frames())[0]
    cases = {
        "nan": ((p_ns, np.full_like(p, np.nan), q), "finite position"),
        "zeroq": ((p_ns, p, np.zeros_like(q)), "non-zero quaternion"),
        "onestamp": ((np.full_like(p_ns, p_ns[0]), p, q), "share one stamp"),
        "early": ((p_ns - (p_ns[-1] - first_frame) - 10**9, p, q), "do not overlap"),
    }
    for name, (poses, reason) in cases.items():
        # the writer refuses NaN poses, so the reader hands them over (as from a foreign bag)
        monkeypatch.setattr(RadarBagReader, "read_poses", lambda self, poses=poses: poses)
        with pytest.raises(ValueError, match="zero evaluable frames") as info:
            evaluate_bag(wall_bag)
        assert str(wall_bag) in str(info.value) and reason in str(info.value), (
            name,
            str(info.value),
        )


@pytest.mark.compile
def test_frames_out_of_order_name_the_bag(wall_bag, tmp_path, capsys, monkeypatch):
    # header stamps out of order against the log order (the writer logs at the stamp, so the
    # reader's frames are patched, as from a foreign recorder)
    original = RadarBagReader.iter_frames

    def swapped(self, complex_=True):
        frames = list(original(self, complex_))
        (s2, c2), (s3, c3) = frames[2], frames[3]
        frames[2], frames[3] = (s3, c2), (s2, c3)
        yield from frames

    monkeypatch.setattr(RadarBagReader, "iter_frames", swapped)
    rc = main(
        [
            "evaluate",
            str(wall_bag),
            "--out",
            str(tmp_path / "rep"),
            "--quiet",
            "--methods",
            "radar",
        ]
    )
    err = capsys.readouterr().err.strip().splitlines()
    assert (
        rc == 2
        and len(err) == 1
        and str(wall_bag) in err[0]
        and "increasing stamp order" in err[0]
    )


@pytest.mark.compile
def test_results_json_is_strict_json_with_null(wall_bag, tmp_path):
    out = tmp_path / "rep"
    assert (
        main(["evaluate", str(wall_bag), "--out", str(out), "--quiet", "--methods", "radar"]) == 0
    )
    text = (out / "results.json").read_text()
    assert "NaN" not in text
    data = json.loads(
        text, parse_constant=lambda c: pytest.fail(f"non-standard JSON constant {c}")
    )
    assert data["results"]["radar"]["distance"]["outlier_fraction"] is None  # NaN -> null
    assert isinstance(data["results"]["radar"]["distance"]["rmse"], float)
    assert json_safe({"a": [np.float32("nan"), np.inf, 1.5, np.int64(2)]}) == {
        "a": [None, None, 1.5, 2]
    }


def test_unknown_method_is_one_line(wall_bag, capsys):
    rc = main(["evaluate", str(wall_bag), "--methods", "radar,FOO", "--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "FOO" in err[0]


@pytest.mark.compile
def test_numpy_backend_gives_the_same_table_without_torch(wall_bag, tmp_path):
    """``evaluate --backend numpy`` (scipy.fft, no torch import) gives the torch backend's
    figures: the baselines pick peaks, which float32 rounding of the maps does not move."""
    import subprocess
    import sys

    out_np, out_auto = tmp_path / "np", tmp_path / "auto"
    code = (
        "import sys; sys.modules['torch'] = None\n"  # import torch raises ImportError
        "from radar_repr_ros.cli.main import main\n"
        f"sys.exit(main(['evaluate', {str(wall_bag)!r}, '--out', {str(out_np)!r}, "
        "'--quiet', '--methods', 'radar', '--backend', 'numpy']))\n"
    )
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    assert (
        main(["evaluate", str(wall_bag), "--out", str(out_auto), "--quiet", "--methods", "radar"])
        == 0
    )
    a = json.loads((out_np / "results.json").read_text())["results"]["radar"]
    b = json.loads((out_auto / "results.json").read_text())["results"]["radar"]
    for task in ("distance", "velocity"):
        assert a[task]["count"] == b[task]["count"] > 0
        for key in ("rmse", "median", "iqr"):
            assert a[task][key] == pytest.approx(b[task][key], abs=1e-9)
