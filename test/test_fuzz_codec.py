"""Fuzz the message codec (``radar_repr_ros.codec``) with seeded random malformed ``Image`` fields.

Each case starts from a good ADC, map or latent image and breaks one to three fields: height,
width, step, encoding, is_bigendian and data (wrong length, wrong type, odd dtypes, negative or
huge sizes, floats, strings, None).  It is decoded with ``adc_from_msg`` / ``map_from_msg`` /
``decode_latent`` (what the nodes use) and ``adc_from_image_fields`` (what the bag reader
uses).  Every case must end in a :class:`CodecError` with one line, or in the array the good
fields decode to, bit for bit.  ``RADAR_REPR_FUZZ_CASES`` (default 200) scales it.
"""

from __future__ import annotations

import array
import os
from types import SimpleNamespace

import numpy as np
import pytest

from radar_repr_ros.codec import (
    CodecError,
    adc_from_image_fields,
    adc_from_msg,
    adc_image_fields,
    decode_latent,
    latent_image_fields,
    map_from_msg,
    map_image_fields,
)
from radar_repr_ros.config import RadarConfig

CASES = int(os.environ.get("RADAR_REPR_FUZZ_CASES", "200"))
SEED = int(os.environ.get("RADAR_REPR_FUZZ_SEED", "9"))
CFG = RadarConfig(num_chirps=8, num_samples=32)
FIELD_NAMES = ("height", "width", "step", "encoding", "is_bigendian", "data")


def good_images(rng: np.random.Generator) -> dict:
    iq = rng.integers(-32768, 32767, size=CFG.cube_shape + (2,), dtype=np.int16)
    rd = rng.normal(size=(CFG.num_samples, CFG.num_chirps)).astype(np.float32)
    mean, std = rng.normal(size=32).astype(np.float32), rng.random(32).astype(np.float32)
    return {
        "adc": (adc_image_fields(iq), iq),
        "map": (map_image_fields(rd), rd),
        "latent": (latent_image_fields(mean, std), np.stack([mean, std])),
    }


def bad_value(rng: np.random.Generator, name: str, good: dict):
    if name == "data":
        raw = np.asarray(good["data"]).tobytes()
        options = [
            lambda: raw[:-1],
            lambda: raw + b"\0",
            lambda: b"",
            lambda: raw[: len(raw) // 2],
            lambda: None,
            lambda: "not bytes",
            lambda: 5,
            lambda: list(raw[:8]) + [300],
            lambda: [-1] * len(raw),
            lambda: np.frombuffer(raw, np.uint8).astype(np.float64),
            lambda: np.frombuffer(raw, np.int16),
            lambda: np.frombuffer(raw, np.uint8)[::2],
            lambda: np.frombuffer(raw, np.uint8).reshape(-1, 4)[:, :2],
            lambda: array.array("B", raw),
            lambda: bytearray(raw),
            lambda: memoryview(raw),
            lambda: list(raw),
            lambda: np.zeros(0, np.uint8),
            lambda: [[1, 2], [3]],
        ]
    elif name == "encoding":
        options = [
            lambda: "16UC2",
            lambda: "",
            lambda: None,
            lambda: 5,
            lambda: b"16SC2",
            lambda: "16sc2",
            lambda: "32FC1",
            lambda: "16SC2",
            lambda: "16SC2 ",
            lambda: ["16SC2"],
        ]
    elif name == "is_bigendian":
        options = [
            lambda: 1,
            lambda: 2,
            lambda: -1,
            lambda: True,
            lambda: None,
            lambda: "0",
            lambda: "x",
            lambda: 0.5,
            lambda: 0,
        ]
    else:
        value = good[name]
        options = [
            lambda: -value,
            lambda: 0,
            lambda: value + 1,
            lambda: value - 1,
            lambda: value * 2,
            lambda: 2**62,
            lambda: -(2**62),
            lambda: float(value),
            lambda: value + 0.5,
            lambda: str(value),
            lambda: "abc",
            lambda: None,
            lambda: [value],
            lambda: np.int64(value),
            lambda: np.uint32(value),
            lambda: float("nan"),
            lambda: True,
            lambda: 10**30,
        ]
    return options[int(rng.integers(len(options)))]()


DECODERS = {
    "adc": [
        ("adc_from_msg", lambda m: adc_from_msg(m, CFG)),
        (
            "adc_from_image_fields",
            lambda m: adc_from_image_fields(
                m.height, m.width, m.encoding, m.step, m.data, CFG, is_bigendian=m.is_bigendian
            ),
        ),
    ],
    "map": [
        ("map_from_msg", lambda m: map_from_msg(m)),
        (
            "map_from_msg expected",
            lambda m: map_from_msg(m, expected_shape=(CFG.num_samples, CFG.num_chirps)),
        ),
    ],
    "latent": [
        ("decode_latent", lambda m: decode_latent(m)),
        ("decode_latent any", lambda m: decode_latent(m, None)),
    ],
}


def test_fuzz_malformed_images():
    counts = {"error": 0, "decoded": 0}
    for i in range(CASES):
        rng = np.random.default_rng([SEED, 2000 + i])
        images = good_images(rng)
        kind = ("adc", "map", "latent")[int(rng.integers(3))]
        fields, expected = images[kind]
        broken = dict(fields)
        changed = {}
        for name in rng.choice(FIELD_NAMES, size=int(rng.integers(1, 4)), replace=False):
            broken[name] = changed[name] = bad_value(rng, str(name), fields)
        msg = SimpleNamespace(**broken)
        shown = {
            k: (v if not hasattr(v, "__len__") or len(v) < 9 else type(v).__name__)
            for k, v in changed.items()
        }
        for dname, decode in DECODERS[kind]:
            desc = f"case {i} {kind} {dname} with {shown}"
            try:
                out = decode(msg)
            except CodecError as exc:
                assert str(exc) and "\n" not in str(exc), desc
                counts["error"] += 1
                continue
            except Exception as exc:  # noqa: BLE001 - the point of the test
                pytest.fail(f"{desc}: {type(exc).__name__} instead of CodecError: {exc}")
            out = np.stack(out) if isinstance(out, tuple) else out
            if dname == "map_from_msg" or dname == "decode_latent any":
                # no expected shape given: any consistent (height, width) decodes; it must be the
                # bytes of the message, laid out as it says
                assert out.dtype == np.float32 and out.ndim == 2, desc
                if out.shape == expected.shape:
                    np.testing.assert_array_equal(out, expected, err_msg=desc)
                else:
                    assert out.size * 4 <= len(np.asarray(broken["data"]).tobytes()), desc
            else:
                assert out.shape == expected.shape and out.dtype == expected.dtype, desc
                np.testing.assert_array_equal(out, expected, err_msg=desc)
            counts["decoded"] += 1
    print(f"\ncodec fuzz: {CASES} images, {sum(counts.values())} decodes: {counts}")
    assert counts["error"] > 0 and counts["decoded"] > 0


def test_good_images_decode_exactly():
    images = good_images(np.random.default_rng(0))
    for kind, (fields, expected) in images.items():
        for _, decode in DECODERS[kind]:
            out = decode(SimpleNamespace(**fields))
            np.testing.assert_array_equal(
                np.stack(out) if isinstance(out, tuple) else out, expected
            )
