"""Fuzz the bag reader with seeded random corruption of a small bag's structural bytes.

The bag (5 frames in 3 MCAP chunks, poses, scene, mount) is corrupted by bit flips, random bytes,
short random runs and truncations, aimed at the MCAP header, the chunk record headers, the
message indexes, the rosbag2 metadata record, the summary (schemas, channels, chunk indexes,
statistics, summary offsets), the footer and metadata.yaml, and a few at the compressed chunk
payloads.  Every case must end in one of two ways:

* a :class:`BagError` with one line that names the bag, from opening, reading or ``info``; or
* a read identical to the good bag's: config, scene, mount, every frame (stamps and int16
  I/Q), every pose, and ``info``'s frame count.

Never another exception, never fewer frames without an error.  ``RADAR_REPR_FUZZ_CASES``
(default 200) sets the number of cases; ``RADAR_REPR_FUZZ_SEED`` the base seed.
"""

from __future__ import annotations

import os
import shutil
import warnings
from pathlib import Path

import numpy as np
import pytest
from helpers.bags import write_small_bag
from helpers.mcap import data_records, mcap_file, summary_records

from radar_repr_ros.bag.errors import BagError
from radar_repr_ros.bag.reader import RadarBagReader, bag_summary

CASES = int(os.environ.get("RADAR_REPR_FUZZ_CASES", "200"))
SEED = int(os.environ.get("RADAR_REPR_FUZZ_SEED", "9"))


def read_everything(bag: Path) -> dict:
    """All a consumer can get from a bag (the reader and ``radar-repr info``), as plain values."""
    with RadarBagReader(bag) as r:
        out = {
            "config": r.config,
            "scene": r.scene,
            "mount": r.radar_mount,
            "frame_count": r.frame_count,
        }
        frames = [(stamp, np.array(iq)) for stamp, iq in r.iter_frames(complex_=False)]
        out["stamps"] = [s for s, _ in frames]
        out["frames"] = [iq for _, iq in frames]
        out["poses"] = r.read_poses()
    summary = bag_summary(bag)
    out["info_frames"] = (summary["frame_count"], summary["frames_decoded"])
    return out


def assert_same(got: dict, good: dict) -> None:
    for key in ("config", "scene", "mount", "frame_count", "stamps", "info_frames"):
        assert got[key] == good[key], key
    assert len(got["frames"]) == len(good["frames"])
    for a, b in zip(got["frames"], good["frames"], strict=True):
        np.testing.assert_array_equal(a, b)
    for a, b in zip(got["poses"], good["poses"], strict=True):
        np.testing.assert_array_equal(a, b)


@pytest.fixture(scope="module")
def good(tmp_path_factory):
    bag = tmp_path_factory.mktemp("fuzz") / "good"
    write_small_bag(bag)
    mcap = mcap_file(bag).read_bytes()
    return bag, mcap, (bag / "metadata.yaml").read_bytes(), read_everything(bag)


def structural_regions(mcap: bytes) -> list[tuple[str, int, int]]:
    """(name, start, end) byte ranges of the MCAP file that hold structure, not message payload."""
    regions = [("magic", 0, 8)]
    for op, pos, length in data_records(mcap):
        if op == 0x06:  # chunk: opcode, length, times, sizes, crc, compression, records length
            regions.append(("chunk header", pos, pos + 9 + 40 + 4))
            regions.append(("chunk payload", pos + 9 + 40 + 4, pos + 9 + length))
        else:
            regions.append(
                (
                    {
                        0x01: "header",
                        0x07: "message index",
                        0x0C: "rosbag2 metadata",
                        0x0F: "data end",
                    }.get(op, f"record {op:#x}"),
                    pos,
                    pos + 9 + length,
                )
            )
    for op, pos, length in summary_records(mcap):
        name = {
            0x03: "schema",
            0x04: "channel",
            0x08: "chunk index",
            0x0B: "statistics",
            0x0D: "metadata index",
            0x0E: "summary offset",
            0x02: "footer",
        }.get(op, f"summary {op:#x}")
        regions.append((name, pos, pos + 9 + length))
    regions.append(("end magic", len(mcap) - 8, len(mcap)))
    return regions


def mutate(
    rng: np.random.Generator, mcap: bytes, meta: bytes, regions
) -> tuple[str, bytes, bytes]:
    """One random corruption: (description, new mcap bytes, new metadata.yaml bytes)."""
    target = rng.choice(["mcap", "yaml"], p=[0.8, 0.2])
    kind = rng.choice(["flip", "byte", "run", "truncate"], p=[0.5, 0.2, 0.15, 0.15])
    if target == "mcap":
        names = sorted({r[0] for r in regions})
        # every kind of region equally likely, whatever its size; payloads rarely (checksummed)
        weights = np.array([0.2 if n == "chunk payload" else 1.0 for n in names])
        name = names[rng.choice(len(names), p=weights / weights.sum())]
        spans = [r for r in regions if r[0] == name]
        _, start, end = spans[rng.integers(len(spans))]
        buf = bytearray(mcap)
    else:
        name, start, end, buf = "metadata.yaml", 0, len(meta), bytearray(meta)
    pos = int(rng.integers(start, end))
    if kind == "flip":
        bit = int(rng.integers(8))
        buf[pos] ^= 1 << bit
        what = f"flip bit {bit} of byte {pos}"
    elif kind == "byte":
        value = int(rng.integers(256))
        buf[pos] = value
        what = f"set byte {pos} to {value}"
    elif kind == "run":
        n = int(rng.integers(2, 17))
        buf[pos : pos + n] = rng.integers(
            0, 256, size=len(buf[pos : pos + n]), dtype=np.uint8
        ).tobytes()
        what = f"random run of {n} bytes at {pos}"
    else:
        del buf[pos:]
        what = f"truncate at byte {pos}"
    desc = f"{target} {name}: {what}"
    return (desc, bytes(buf), meta) if target == "mcap" else (desc, mcap, bytes(buf))


@pytest.mark.slow
def test_fuzz_structural_corruption(good, tmp_path):
    bag, mcap, meta, reference = good
    regions = structural_regions(mcap)
    assert {"chunk index", "channel", "statistics", "footer", "message index"} <= {
        r[0] for r in regions
    }
    outcomes = {"error": 0, "identical": 0}
    kinds_with_errors: dict[str, int] = {}
    case_bag = tmp_path / "case" / bag.name  # same name: metadata.yaml's file list stays valid
    for i in range(CASES):
        rng = np.random.default_rng([SEED, i])
        desc, new_mcap, new_meta = mutate(rng, mcap, meta, regions)
        if case_bag.exists():
            shutil.rmtree(case_bag)
        case_bag.mkdir(parents=True)
        (case_bag / mcap_file(bag).name).write_bytes(new_mcap)
        (case_bag / "metadata.yaml").write_bytes(new_meta)
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                got = read_everything(case_bag)
        except BagError as exc:
            message = str(exc)
            assert "\n" not in message and str(case_bag) in message, (
                f"case {i} ({desc}): {message!r}"
            )
            outcomes["error"] += 1
            region = desc.split(":")[0]
            kinds_with_errors[region] = kinds_with_errors.get(region, 0) + 1
            continue
        except Exception as exc:  # noqa: BLE001 - the point of the test
            pytest.fail(f"case {i} ({desc}): {type(exc).__name__} instead of BagError: {exc}")
        try:
            assert_same(got, reference)
        except AssertionError as exc:
            pytest.fail(f"case {i} ({desc}): read succeeded but differs from the good bag: {exc}")
        outcomes["identical"] += 1
    by_region = dict(sorted(kinds_with_errors.items()))
    print(f"\nbag fuzz: {CASES} cases, {outcomes}, errors by region: {by_region}")
    assert outcomes["error"] > 0  # the corruption does reach the reader


def test_good_bag_is_read_identically_by_the_oracle(good):
    """The oracle itself: the untouched bag passes, and a differing frame would be caught."""
    bag, _, _, reference = good
    assert reference["frame_count"] == 5 and reference["info_frames"] == (5, 5)
    assert_same(read_everything(bag), reference)
    altered = dict(reference, frames=[f.copy() for f in reference["frames"]])
    altered["frames"][3][0, 0, 0, 0] += 1
    with pytest.raises(AssertionError):
        assert_same(altered, reference)


@pytest.mark.parametrize(
    "old, new",
    [
        (b"\n  message_count: 13", b"\n  message_count: q3"),  # found by the fuzz
        (b"message_count: 5", b"message_count: five"),
        (b"\n    nanoseconds_since_epoch: ", b"\n    nanoseconds_since_epoch: 1.5"),
    ],
)
def test_fuzz_findings_stay_fixed(good, tmp_path, old, new):
    """metadata.yaml counts or times that are not integers: a BagError, not a ValueError from
    int()."""
    bag, mcap, meta, _ = good
    assert old in meta
    case = tmp_path / bag.name
    case.mkdir()
    (case / mcap_file(bag).name).write_bytes(mcap)
    (case / "metadata.yaml").write_bytes(meta.replace(old, new, 1))
    with pytest.raises(BagError, match="corrupt or was edited"):
        read_everything(case)
