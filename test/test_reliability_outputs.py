"""Output files of issue 34 ("Reliability round 3"): ``pipeline --record-view`` and ``--report``
follow the rules of every other output (refused when it exists or is an input, written to a
temporary sibling and renamed on success, a failed write is one error line), and an ``--out``
folder is locked against a second concurrent run."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest
from helpers.cli import assert_one_line_error, run_cli
from helpers.graph import simulate_bag

from radar_repr_ros.outputs import (
    LOCK_NAME,
    check_not_an_input,
    check_output_file,
    lock_output_folder,
)

PIPELINE = ("pipeline", "--model", "none", "--quiet", "--timeout", "120")


@pytest.fixture(scope="module")
def bag(tmp_path_factory) -> Path:
    return simulate_bag(tmp_path_factory.mktemp("bags") / "wall", "wall", 3, 1)


def _snapshot(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


# --- row 4: --record-view onto an existing file or onto the input bag --------------------------
@pytest.mark.parametrize("overwrite", [False, True])
def test_record_view_onto_the_input_bag_is_refused_and_the_bag_kept(
    bag, tmp_path, capsys, overwrite
):
    before = _snapshot(bag)
    mcap = next(bag.glob("*.mcap"))
    link = tmp_path / "link.mcap"  # the same inode outside the bag folder
    os.link(mcap, link)
    extra = ["--overwrite"] if overwrite else []
    for target, words in (
        (mcap, ["is an input of this run"] if overwrite else ["exists", "--overwrite"]),
        (link, ["is an input of this run"] if overwrite else ["exists", "--overwrite"]),
        (bag / "new.mcap", ["inside the input folder", str(bag)]),
    ):
        capsys.readouterr()
        rc, _out, err = run_cli(
            capsys, *PIPELINE, bag, "--view", "--port", "0", "--record-view", target, *extra
        )
        assert_one_line_error(rc, err, "--record-view", str(target), *words)
    assert _snapshot(bag) == before


def test_record_view_onto_an_existing_file_needs_overwrite(bag, tmp_path, capsys):
    old = tmp_path / "old.mcap"
    old.write_bytes(b"keep")
    rc, _out, err = run_cli(capsys, *PIPELINE, bag, "--view", "--port", "0", "--record-view", old)
    assert_one_line_error(rc, err, "--record-view", str(old), "--overwrite")
    assert old.read_bytes() == b"keep"


def test_a_weights_file_is_an_input_of_the_run(tmp_path):
    weights = tmp_path / "rd_encoder.safetensors"
    weights.write_bytes(b"w")
    with pytest.raises(ValueError, match="is an input of this run"):
        check_not_an_input(tmp_path / "." / weights.name, [weights], option="--record-view")
    check_not_an_input(tmp_path / "other.mcap", [weights], option="--record-view")


# --- row 5: --record-view /dev/full or a full disk ---------------------------------------------
@pytest.mark.skipif(not Path("/dev/full").exists(), reason="needs Linux's /dev/full")
@pytest.mark.parametrize("overwrite", [False, True])
def test_record_view_on_dev_full_is_refused_up_front(bag, capsys, overwrite):
    extra = ["--overwrite"] if overwrite else []
    rc, _out, err = run_cli(
        capsys, *PIPELINE, bag, "--view", "--port", "0", "--record-view", "/dev/full", *extra
    )
    assert_one_line_error(rc, err, "--record-view /dev/full")


@pytest.mark.skipif(not Path("/dev/full").exists(), reason="needs Linux's /dev/full")
def test_a_device_is_never_replaced_by_an_output(tmp_path):
    device = tmp_path / "full.mcap"
    device.symlink_to("/dev/full")
    with pytest.raises(ValueError, match="not a regular file"):
        check_output_file(device, ".mcap", overwrite=True, option="--record-view")


@pytest.mark.ros
@pytest.mark.skipif(not Path("/dev/full").exists(), reason="needs Linux's /dev/full")
def test_a_full_disk_under_the_recording_is_one_error_line_and_no_file(bag, tmp_path, capsys):
    """The recording's temporary sibling lands on /dev/full (every write: ENOSPC, as on a full
    disk): one error line naming the file, exit 2, the old file kept, no temporary file left."""
    target = tmp_path / "view.mcap"
    target.write_bytes(b"old")
    (tmp_path / f".view.mcap.{os.getpid()}.tmp").symlink_to("/dev/full")
    capsys.readouterr()
    rc, out, err = run_cli(
        capsys,
        *PIPELINE,
        bag,
        "--view",
        "--port",
        "0",
        "--record-view",
        target,
        "--overwrite",
    )
    # (the "[pipeline] Foxglove view on ..." line came before: the run had started)
    others = [line for line in err.splitlines() if not line.startswith("[pipeline] Foxglove")]
    assert_one_line_error(rc, "\n".join(others), f"--record-view {target}", "not written")
    assert "evaluated" in out and "NOT COMPLETE (no recording written)" in out
    assert "complete in" not in out  # the table, then no claim of success
    assert target.read_bytes() == b"old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["view.mcap"]


@pytest.mark.ros
def test_record_view_into_a_new_folder_is_written_whole(bag, tmp_path, capsys):
    """Row 22 (part): a --record-view folder that does not exist yet is made, not reported as
    'cannot serve on 127.0.0.1:0'; the recording is renamed into place whole."""
    target = tmp_path / "new" / "view.mcap"
    rc, _out, err = run_cli(
        capsys, *PIPELINE, bag, "--view", "--port", "0", "--record-view", target
    )
    assert rc == 0, err
    from radar_repr_ros.viz.recording import read_view, recording_complete

    assert recording_complete(target) and "/viz/detections" in read_view(target)
    assert sorted(p.name for p in target.parent.iterdir()) == ["view.mcap"]


@pytest.mark.ros
def test_a_timed_out_run_keeps_its_whole_recording(bag, tmp_path, capsys):
    """As the partial report is kept, so is the recording of what the view served (renamed into
    place whole, exit 1 for the timeout)."""
    target = tmp_path / "view.mcap"
    rc, out, err = run_cli(
        capsys,
        *PIPELINE[:-2],
        "--timeout",
        "0.5",
        "--rate",
        "0.2",
        bag,
        "--view",
        "--port",
        "0",
        "--record-view",
        target,
    )
    from radar_repr_ros.viz.recording import recording_complete

    assert rc == 1 and "PARTIAL (timeout)" in out, (rc, out, err)
    assert recording_complete(target)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["view.mcap"]


def test_viz_node_names_a_missing_record_folder(tmp_path):
    pytest.importorskip("rclpy")
    from radar_repr_ros.nodes.viz_node import check_record

    check_record("")
    check_record(str(tmp_path / "view.mcap"))
    with pytest.raises(ValueError, match="does not exist"):
        check_record(str(tmp_path / "nope" / "view.mcap"))


# --- row 16: --report that cannot be written ---------------------------------------------------
@pytest.mark.parametrize(
    "where, words",
    [
        ("/dev/null", ["is not a folder"]),
        ("/proc/nope", ["cannot be written"]),
        ("FILE", ["is not a folder"]),
        ("BAG", ["is an input of this run"]),
    ],
)
def test_a_report_folder_that_cannot_be_written_is_refused_up_front(
    bag, tmp_path, capsys, where, words
):
    report = {"FILE": tmp_path / "notes.txt", "BAG": bag}.get(where, Path(where))
    if where == "FILE":
        report.write_text("keep")
    rc, _out, err = run_cli(capsys, *PIPELINE, bag, "--report", report)
    assert_one_line_error(rc, err, f"--report {report}", *words)
    if where == "FILE":
        assert report.read_text() == "keep"


@pytest.mark.ros
def test_a_report_that_fails_to_write_is_exit_2_naming_the_folder(
    bag, tmp_path, capsys, monkeypatch
):
    from radar_repr_ros.nodes.live_eval import LiveEvaluation

    def full_disk(self, out_dir, **kwargs):
        raise OSError(28, "No space left on device", str(Path(out_dir) / "table2.txt"))

    monkeypatch.setattr(LiveEvaluation, "write", full_disk)
    report = tmp_path / "report"
    rc, out, err = run_cli(capsys, *PIPELINE, bag, "--report", report)
    assert_one_line_error(rc, err, f"--report {report}", "No space left on device")
    assert "report:" not in out and "complete" not in out.replace("NOT COMPLETE", "")
    assert not (report / "results.json").exists()


# --- row 17: two runs into one --out folder ----------------------------------------------------
@pytest.fixture
def held_by_another_process(tmp_path):
    """A folder that another live process (a python child) holds with lock_output_folder, as a
    first ``radar-repr evaluate --out`` does while it runs; yields (folder, the child's pid)."""
    import subprocess

    out = tmp_path / "report"
    code = (
        "import sys\n"
        "from radar_repr_ros.outputs import lock_output_folder\n"
        f"lock = lock_output_folder({str(out)!r})\n"
        "print('held', flush=True)\n"
        "sys.stdin.read()\n"
    )
    child = subprocess.Popen(
        [sys.executable, "-c", code, "evaluate", "first"],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert child.stdout.readline().strip() == "held"
        yield out, child.pid
    finally:
        child.stdin.close()  # the child reads EOF, ends, and its lock goes with it
        child.wait(timeout=30)


def test_a_second_evaluate_into_a_held_out_folder_is_refused_naming_the_first(
    bag, held_by_another_process, capsys
):
    """Old code: both runs exit 0 and the folder mixes their files."""
    out, pid = held_by_another_process
    rc, _out, err = run_cli(capsys, "evaluate", bag, "--methods", "radar", "--out", out)
    assert_one_line_error(rc, err, f"--out {out}", "another run", f"pid {pid}", "evaluate first")
    assert sorted(p.name for p in out.iterdir()) == [LOCK_NAME]  # the refused run wrote nothing


def test_pipeline_report_and_protocols_out_take_the_same_lock(bag, tmp_path, capsys):
    out = tmp_path / "report"
    with lock_output_folder(out, option="--out"):
        rc, _out, err = run_cli(capsys, *PIPELINE, bag, "--report", out)
        assert_one_line_error(rc, err, f"--report {out}", f"pid {os.getpid()}")
        rc, _out, err = run_cli(capsys, "protocols", "--out", out, "--quiet")
        assert_one_line_error(rc, err, f"--out {out}", f"pid {os.getpid()}")


def test_the_lock_names_its_holder_and_goes_with_it(tmp_path):
    out = tmp_path / "new" / "report"
    with lock_output_folder(out) as lock:
        assert lock.folder == out
        holder = (out / LOCK_NAME).read_text()
        assert f"pid {os.getpid()}:" in holder and Path(sys.argv[0]).name in holder
        with pytest.raises(ValueError, match=f"pid {os.getpid()}"):
            lock_output_folder(out)
    assert list(tmp_path.iterdir()) == []  # released: no lock file, no empty folder it made
    out.mkdir(parents=True)
    (out / "results.json").write_text("{}")
    lock_output_folder(out).release()  # the next run gets it; the run's files stay
    assert [p.name for p in out.iterdir()] == ["results.json"]


def test_a_stale_lock_file_of_a_killed_run_is_taken_over(tmp_path):
    """kill -9 leaves the lock file but not the lock (the kernel drops a flock with its holder)."""
    (tmp_path / LOCK_NAME).write_text("pid 1: radar-repr evaluate (killed)\n")
    with lock_output_folder(tmp_path):
        assert f"pid {os.getpid()}:" in (tmp_path / LOCK_NAME).read_text()


def test_a_lock_file_removed_by_its_holder_is_not_locked_in_its_place(tmp_path, monkeypatch):
    """A run that opened the lock file just before its holder removed it and let go must not
    lock that removed file (a third run would then lock a new one beside it)."""
    import radar_repr_ros.outputs as outputs

    first = lock_output_folder(tmp_path)
    real_open = open
    opened = []

    def open_then_holder_leaves(path, *a, **kw):
        handle = real_open(path, *a, **kw)
        if not opened:
            opened.append(path)
            first.release()  # between this open and its flock: the holder ends
        return handle

    monkeypatch.setattr(outputs, "open", open_then_holder_leaves, raising=False)
    second = lock_output_folder(tmp_path)
    monkeypatch.undo()
    try:
        with pytest.raises(ValueError, match="another run"):
            lock_output_folder(tmp_path)  # a third run meets the second's lock
    finally:
        second.release()
