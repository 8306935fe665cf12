"""``radar-repr`` run in this process, and its one-line error policy."""

from __future__ import annotations

from radar_repr_ros.cli.main import main


def run_cli(capsys, *argv) -> tuple[int, str, str]:
    """(exit status, stdout, stderr) of ``radar-repr argv`` run in this process."""
    try:
        rc = main([str(a) for a in argv])
    except SystemExit as exc:  # argparse usage errors
        rc = exc.code
    out, err = capsys.readouterr()
    return rc, out, err


def assert_one_line_error(rc: int, err: str, *words: str) -> str:
    """Exit status 2 and exactly one stderr line ``radar-repr: error: ...`` containing
    ``words``; returns that line."""
    lines = [line for line in err.splitlines() if line.strip()]
    errors = [line for line in lines if line.startswith("radar-repr: error: ")]
    others = [
        line
        for line in lines
        if line not in errors and not line.startswith("radar-repr: warning: ")
    ]
    assert rc == 2, (rc, err)
    assert len(errors) == 1 and not others, err
    for word in words:
        assert word in errors[0], (word, errors[0])
    return errors[0]
