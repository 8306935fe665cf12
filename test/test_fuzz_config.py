"""Fuzz RadarConfig with seeded random dictionaries: wrong types, wrong values, unknown keys.

Each dictionary goes through ``from_dict`` and, where it can be written, through JSON and YAML
text (``from_json`` / ``from_yaml``, as ``--config FILE`` and a bag's ``/radar/config`` do).  Every
case must end in a :class:`ConfigError` with one line naming the offending field or key, or in a
config whose fields are plain ints/floats/strings, whose derived values are finite, and that
survives ``to_json`` -> ``from_json`` unchanged.  ``RADAR_REPR_FUZZ_CASES`` (default 200) scales
it.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import fields
from functools import partial

import numpy as np
import pytest
import yaml

from radar_repr_ros.config import ConfigError, RadarConfig

CASES = int(os.environ.get("RADAR_REPR_FUZZ_CASES", "200"))
SEED = int(os.environ.get("RADAR_REPR_FUZZ_SEED", "9"))
FIELDS = [f.name for f in fields(RadarConfig)]
DEFAULTS = RadarConfig().to_dict()


def wrong_value(rng: np.random.Generator, name: str):
    """A value of a random wrong (or borderline) kind for field ``name``."""
    good = DEFAULTS.get(name, 1.0)
    choices = [
        lambda: str(good),
        lambda: "",
        lambda: "abc",
        lambda: True,
        lambda: False,
        lambda: None,
        lambda: [good],
        lambda: {"v": good},
        lambda: float("nan"),
        lambda: float("inf"),
        lambda: -float("inf"),
        lambda: 0,
        lambda: -1,
        lambda: 10**400,
        lambda: -(10**30),
        lambda: 1e300,
        lambda: 0.5,
        lambda: (
            np.float32(good)
            if isinstance(good, float)
            else np.int32(good if isinstance(good, int) else 7)
        ),
        lambda: np.bool_(True),
        lambda: b"12",
        lambda: complex(1, 1),
        lambda: int(rng.integers(-5, 4096)),
        lambda: float(rng.normal() * 10.0 ** int(rng.integers(-12, 13))),
        lambda: 3,
    ]
    return choices[int(rng.integers(len(choices)))]()


def random_dict(rng: np.random.Generator) -> dict:
    data = {} if rng.random() < 0.3 else dict(DEFAULTS)
    for _ in range(int(rng.integers(1, 4))):
        action = rng.choice(
            ["wrong", "drop", "unknown", "extra", "odd"], p=[0.55, 0.1, 0.15, 0.1, 0.1]
        )
        if action == "wrong":
            name = FIELDS[int(rng.integers(len(FIELDS)))]
            data[name] = wrong_value(rng, name)
        elif action == "drop" and data:
            data.pop(list(data)[int(rng.integers(len(data)))])
        elif action == "unknown":
            key = [
                lambda: "bogus_field",
                lambda: 1,
                lambda: 2.5,
                lambda: None,
                lambda: True,
                lambda: (1, 2),
                lambda: "num_chirps ",
            ][int(rng.integers(7))]()
            data[key] = wrong_value(rng, "frame_rate_hz")
        elif action == "extra":
            data["extra"] = [
                lambda: 5,
                lambda: {"note": "x"},
                lambda: {"a": float("nan")},
                lambda: {1: 2},
                lambda: {"s": {1, 2}},
                lambda: [1, 2],
                lambda: {"deep": {"ok": [1, "b"]}},
            ][int(rng.integers(7))]()
        elif action == "odd":
            data["num_chirps"] = int(rng.choice([1, 3, 63, 127, 129]))
    return data


def check_outcome(make, desc: str) -> str:
    try:
        cfg = make()
    except ConfigError as exc:
        message = str(exc)
        assert message and "\n" not in message, f"{desc}: {message!r}"
        return "error"
    except Exception as exc:  # noqa: BLE001 - the point of the test
        pytest.fail(f"{desc}: {type(exc).__name__} instead of ConfigError: {exc}")
    for f in fields(cfg):
        value = getattr(cfg, f.name)
        kind = {"frame_id": str, "extra": dict}.get(f.name, type(DEFAULTS.get(f.name, 0.0)))
        assert type(value) is kind, f"{desc}: {f.name} = {value!r} ({type(value).__name__})"
    assert all(math.isfinite(v) for v in cfg.derived().values()), desc
    assert cfg.num_chirps % 2 == 0, desc
    again = RadarConfig.from_json(cfg.to_json())
    assert again == cfg and again.extra == cfg.extra, desc
    return "valid"


def test_fuzz_config_dicts():
    counts = {"error": 0, "valid": 0}
    for i in range(CASES):
        rng = np.random.default_rng([SEED, 1000 + i])
        data = random_dict(rng)
        desc = f"case {i} {data!r}"[:300]
        counts[check_outcome(partial(RadarConfig.from_dict, data), desc)] += 1
        try:
            text = json.dumps(data, allow_nan=True)
        except (TypeError, ValueError):
            text = None
        if text is not None:
            counts[check_outcome(partial(RadarConfig.from_json, text), desc + " via JSON")] += 1
        try:
            ytext = yaml.safe_dump(data)
        except yaml.YAMLError:
            ytext = None
        if ytext is not None:
            counts[check_outcome(partial(RadarConfig.from_yaml, ytext), desc + " via YAML")] += 1
    print(f"\nconfig fuzz: {CASES} dicts, {sum(counts.values())} parses: {counts}")
    assert counts["error"] > 0 and counts["valid"] > 0


@pytest.mark.parametrize(
    "text",
    [
        "[1, 2]",
        "5",
        "null",
        '"frame_rate_hz"',
        "{",
        '{"frame_rate_hz": NaN}',
        '{"num_chirps": 1e999}',
    ],
)
def test_json_that_is_not_a_config(text):
    with pytest.raises(ConfigError):
        RadarConfig.from_json(text)


def test_fuzz_findings_stay_fixed():
    """What the config fuzz found: a multi-line YAML error message, and values that are each
    finite but span infinite axes (sample_rate_hz 1e300 -> max_range_m inf)."""
    with pytest.raises(ConfigError) as info:
        RadarConfig.from_yaml("? [1, 2]\n: 3\nnum_chirps: 128\n")
    assert "\n" not in str(info.value)
    with pytest.raises(ConfigError, match="non-finite or zero max_range_m"):
        RadarConfig(sample_rate_hz=1e300)
    with pytest.raises(ConfigError, match="noise_power_dbm"):
        RadarConfig(temperature_k=1e-320)
