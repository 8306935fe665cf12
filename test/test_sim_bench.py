"""`radar-repr bench sim` refuses counts it cannot honour with one line and exit 2 (0 used to mean
10 silently, -1 divided by zero)."""

import pytest

from radar_repr_ros.cli.main import main


@pytest.mark.parametrize(
    "flag, value", [("--frames", "-1"), ("--frames", "0"), ("--repeats", "0")]
)
def test_bench_sim_bad_count_is_one_error_line(capsys, flag, value):
    try:
        rc = main(["bench", "sim", flag, value])
    except SystemExit as exc:  # argparse-level errors exit this way
        rc = exc.code
    out, err = capsys.readouterr()
    lines = [line for line in err.splitlines() if line.strip()]
    assert rc == 2 and len(lines) == 1, err
    assert lines[0] == f"radar-repr: error: {flag} must be >= 1, got {value}"
    assert "frames/s" not in out  # nothing was measured
