"""The benchmark commands run end to end (tiny sizes; they print figures, nothing is timed here)."""
import json

import pytest

from radar_repr_ros.cli.main import main


def test_bench_sim_prints_frames_per_second(tmp_path, capsys):
    out = tmp_path / "sim.json"
    assert main(["bench", "sim", "--frames", "1", "--repeats", "1", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "frames/s" in text and "goal: >= 20 frames/s" in text
    rows = json.loads(out.read_text())
    assert [r["scene"] for r in rows] == ["synthetic", "aisles", "wall", "target"]
    assert rows[0]["scatterers"] == 2000 and all(r["frames_per_s"] > 0 for r in rows)


# OpenRadar's aoa_capon builds np.matrix objects: not ours, ignore only that warning.
@pytest.mark.filterwarnings("ignore:the matrix subclass is not the recommended way:PendingDeprecationWarning")
def test_bench_dsp_prints_ratios_against_the_peers(tmp_path, capsys):
    out = tmp_path / "dsp.json"
    assert main(["bench", "dsp", "--frames", "1", "--repeats", "2", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    for peer in ("xwr", "OpenRadar", "pyapril"):
        assert peer in text
    assert text.count("PASS") + text.count("MISS") == 4
    assert out.stat().st_size > 100
