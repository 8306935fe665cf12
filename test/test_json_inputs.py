"""Issue 34 rows 1, 6 and 7: every JSON the package accepts goes through one bounded reader
(:mod:`radar_repr_ros.jsonio`): a size limit, a depth limit checked without recursion, the
consumer's schema, and one error naming the source.

A 100k-deep document used to end ``radar-repr info|evaluate|pipeline`` in a RecursionError
traceback, and a scene mount translation of 2 elements in a numpy ``matmul`` error that named no
bag (after a whole evaluation); both are now one line naming the bag and topic, exit 2.
"""

from __future__ import annotations

import json
import os
import re
import time

import numpy as np
import pytest
from helpers.bags import SCENE, forge_texts
from helpers.cli import assert_one_line_error, run_cli
from helpers.graph import simulate_bag

from radar_repr_ros.bag.errors import BagError
from radar_repr_ros.bag.reader import RadarBagReader
from radar_repr_ros.config import ConfigError, RadarConfig
from radar_repr_ros.dsp.preprocess import MapScaling
from radar_repr_ros.jsonio import (
    MAX_JSON_BYTES,
    MAX_JSON_DEPTH,
    JSONInputError,
    json_depth,
    load_json,
    load_json_file,
)
from radar_repr_ros.models.cache import CacheEntry
from radar_repr_ros.models.runtime_choice import stored_weights_id
from radar_repr_ros.models.weights import WeightsError, parse_meta
from radar_repr_ros.nodes.core import FlowControl, check_replay_event
from radar_repr_ros.sim.scene import Scene, check_scene_dict

DEEP = "[" * 100_000 + "]" * 100_000  # json.loads recurses once per level: RecursionError
DEEP_OBJECT = '{"a": ' + DEEP + "}"
HUGE = '{"pad": "' + "x" * MAX_JSON_BYTES + '"}'


def _mount(**changes):
    mount = {
        "parent": "base_link",
        "child": "radar_link",
        "translation": [0.1, 0.0, 0.05],
        "rotation_xyzw": [0.0, 0.0, 0.0, 1.0],
    }
    return dict(mount, **changes)


# --- the reader itself ----------------------------------------------------------------------


def test_depth_is_measured_without_recursion_and_ignores_strings():
    assert json_depth(DEEP) == 100_000
    assert json_depth('{"a": [1, {"b": "]]]]}}}[[[[[["}], "c\\"[[": []}') == 3
    assert json_depth('"[[[[" 1') == 0


def _depth_by_state_machine(text: str) -> int:
    """The reference: json's own lexing of strings and escapes, one character at a time."""
    depth = deepest = 0
    inside = escaped = False
    for ch in text:
        if inside:
            escaped, inside = (False, True) if escaped else (ch == "\\", ch != '"')
        elif ch == '"':
            inside = True
        elif ch in "[{":
            depth += 1
            deepest = max(deepest, depth)
        elif ch in "]}":
            depth -= 1
    return deepest


def test_depth_scan_agrees_with_json_lexing():
    rng = np.random.default_rng(34)
    for _ in range(3000):  # random texts of quotes, escapes and brackets (escapes in strings)
        text = "".join(rng.choice(list('"[]{}a\\'), size=int(rng.integers(0, 40))))
        outside = re.sub(r'"(?:[^"\\]|\\.)*"', "", text)
        if "\\" not in outside:  # a backslash outside a string: json fails there
            assert json_depth(text) == _depth_by_state_machine(text), text
    doc = {"a\\": ['x\\"[', {"]": "\\\\"}], "b": [[["{"]]]}
    assert json_depth(json.dumps(doc)) == 4


def test_depth_scan_is_linear_in_escaped_quotes():
    """An unterminated string of escaped quotes: a backtracking string regex (the first
    version of this reader) took 35 s on these 80 kB, quadratic in the length."""
    text = '{"a": "' + '\\"' * 40_000
    started = time.perf_counter()
    with pytest.raises(JSONInputError, match="^src: not valid JSON"):
        load_json(text, "src")
    assert time.perf_counter() - started < 5.0


@pytest.mark.parametrize(
    "text, words",
    [
        (DEEP, "nested 100000 levels deep"),
        ("[" * 100_000, "nested 100000 levels deep"),  # unclosed: still measured first
        (HUGE, "over the"),
        ("{", "not valid JSON"),
        ('{"n": ' + "1" * 5000 + "}", "not valid JSON"),  # int() digit limit: a ValueError
        ("[1, 2]", "expected a JSON object, got a JSON array"),
        (b'{"a": "\xff"}', "not UTF-8"),
    ],
)
def test_bad_json_is_one_error_naming_the_source(text, words):
    with pytest.raises(JSONInputError, match="^my/source: ") as info:
        load_json(text, "my/source")
    assert words in str(info.value) and "\n" not in str(info.value)


def test_schema_errors_name_the_source_and_the_value_is_returned():
    assert load_json('{"a": 1}', "src", check=lambda d: d["a"] + 1) == 2
    with pytest.raises(JSONInputError, match="^src: missing key 'b'"):
        load_json('{"a": 1}', "src", check=lambda d: d["b"])
    assert load_json("[1]", "src", expect=None) == [1]
    nested = "[" * MAX_JSON_DEPTH + "]" * MAX_JSON_DEPTH
    assert json_depth(nested) == MAX_JSON_DEPTH and load_json(nested, "src", expect=list)


def test_file_size_is_checked_before_reading(tmp_path):
    big = tmp_path / "big.json"
    with open(big, "wb") as fh:  # sparse: 1 GiB of nothing, never read
        fh.truncate(1 << 30)
    with pytest.raises(JSONInputError, match=f"^{big}: JSON of {1 << 30} bytes"):
        load_json_file(big)
    (tmp_path / "ok.json").write_text('{"a": [1]}')
    assert load_json_file(tmp_path / "ok.json") == {"a": [1]}


# --- the consumers --------------------------------------------------------------------------


@pytest.mark.parametrize("text", [DEEP, DEEP_OBJECT, HUGE])
def test_radar_config_json_and_yaml_are_bounded(tmp_path, text):
    with pytest.raises(ConfigError, match="^/radar/config: "):
        RadarConfig.from_json(text, "/radar/config")
    path = tmp_path / "cfg.json"
    path.write_text(text)
    with pytest.raises(ConfigError, match=f"^radar config {path}: "):
        RadarConfig.from_file(str(path))
    yaml_path = tmp_path / "cfg.yaml"
    yaml_path.write_text("[" * 100_000)
    with pytest.raises(ConfigError, match="nested too deeply"):
        RadarConfig.from_file(str(yaml_path))


def test_every_other_json_consumer_is_bounded(tmp_path):
    with pytest.raises(ValueError, match="^MapScaling JSON: JSON nested"):
        MapScaling.from_json(DEEP_OBJECT)
    with pytest.raises(WeightsError, match="^weights file w.safetensors metadata: JSON nested"):
        parse_meta(DEEP_OBJECT, "weights file w.safetensors")
    entry = tmp_path / "entry"
    entry.mkdir()
    (entry / "meta.json").write_text(DEEP_OBJECT)
    with pytest.raises(ValueError, match="cache entry .* is unreadable .*nested 100001 levels"):
        CacheEntry.open(entry)
    from safetensors.numpy import save_file

    weights = tmp_path / "w.safetensors"
    save_file({"x": np.zeros(1, np.float32)}, str(weights), metadata={"radar_repr": DEEP_OBJECT})
    assert stored_weights_id(weights) == ""


def test_an_earlier_report_list_is_bounded(tmp_path):
    """``evaluate --out`` reads the folder's earlier ``results.json`` (its file list) to remove
    the old report: a deep one raised RecursionError; now it is no list."""
    from radar_repr_ros.tasks.evaluate import previous_report_files

    (tmp_path / "old.png").write_bytes(b"")
    (tmp_path / "results.json").write_text(json.dumps({"files": ["old.png"]}))
    assert previous_report_files(tmp_path) == [tmp_path / "old.png"]
    (tmp_path / "results.json").write_text(DEEP_OBJECT)
    assert previous_report_files(tmp_path) == []


def test_view_recording_json_channels_are_bounded(tmp_path):
    from mcap.writer import Writer

    from radar_repr_ros.viz.recording import read_view

    path = tmp_path / "view.mcap"
    with open(path, "wb") as fh:
        writer = Writer(fh)
        writer.start()
        channel = writer.register_channel("/scene3d", "json", 0)
        writer.add_message(channel, 1, DEEP_OBJECT.encode(), 1)
        writer.finish()
    with pytest.raises(ValueError, match=f"^{path}: /scene3d: JSON nested"):
        read_view(path)


@pytest.mark.parametrize(
    "text",
    [
        DEEP_OBJECT,
        HUGE,
        "[]",
        '{"bag": 0, "complete": 1e999}',  # inf: int() raised OverflowError, not a ValueError
        '{"bag": 0, "complete": "many"}',
    ],
)
def test_progress_messages_are_bounded_and_checked(text):
    flow = FlowControl(max_lag=2)
    flow.new_bag(0)
    with pytest.raises(ValueError, match="^/evaluator/progress: "):
        flow.progress_json(text)
    assert flow.complete == 0 and flow.progress_json('{"bag": 0, "ready": true}') is True


@pytest.mark.parametrize(
    "event, words",
    [
        ({"event": "bag_end", "index": 1e999, "frames": 1}, "index must be an integer"),
        ({"event": "bag_end", "index": 0, "frames": 1, "stamps": [1.5]}, "stamp must be"),
        ({"event": "bag_start", "index": 0, "frames": 1}, "string path"),
        ({"event": 3}, "event must be a string"),
        ({"event": "bogus", "index": 0}, "unknown event 'bogus'"),
        (
            {
                "event": "bag_start",
                "index": 0,
                "path": "b",
                "frames": 1,
                "scene": dict(SCENE, radar_mount=_mount(translation=[0.1, 0.0])),
            },
            "radar_mount needs translation [x, y, z]",
        ),
    ],
)
def test_replay_events_are_checked(event, words):
    with pytest.raises(ValueError) as info:
        check_replay_event(event)
    assert words in str(info.value)
    ok = {"event": "bag_end", "index": 0, "frames": 2, "poses": None, "stamps": [1, 2]}
    assert check_replay_event(ok) is ok


# --- the scene schema (sim/scene.py, the mount schema of geometry.py) -------------------------


@pytest.mark.parametrize(
    "change, words",
    [
        ({"radar_mount": _mount(translation=[0.1, 0.0])}, "got 2 and 4 numbers"),
        ({"radar_mount": _mount(rotation_xyzw=[0, 0, 1])}, "got 3 and 3 numbers"),
        ({"radar_mount": _mount(translation=[0.1, "nan", 0])}, "must be finite"),
        ({"radar_mount": _mount(rotation_xyzw=[0, 0, 0, 0])}, "quaternion non-zero"),
        ({"planes": [dict(SCENE["planes"][0], center=[3.0, 0.0])]}, "center must be 3 finite"),
        ({"planes": [dict(SCENE["planes"][0], normal=[1e999, 0, 0])]}, "normal must be 3"),
        ({"planes": [dict(SCENE["planes"][0], offset=3.0)]}, "unexpected keyword"),
        ({"planes": {"a": 1}}, "planes must be a list of objects"),
        ({"points": [dict(SCENE["points"][0], position=[1.0])]}, "position must be 3"),
        ({"points": [dict(SCENE["points"][0], axis=[0, 0, 0])]}, "zero axis"),
        ({"points": [dict(SCENE["points"][0], rcs_m2="big")]}, "RCS must be finite"),
        ({"task_walls": ["nowhere"]}, "task_walls name planes it lacks: nowhere"),
        ({"target": "reflector"}, "target 'reflector' is not one of its points"),
        ({"task_walls": ["wall_x"]}, "invalid scene description: 'radar_mount'"),
    ],
)
def test_scene_schema_names_the_bad_field(change, words):
    with pytest.raises(ValueError) as info:
        check_scene_dict(dict(SCENE, **change))
    assert words in str(info.value)


def test_scene_schema_accepts_scenes_of_every_origin():
    assert check_scene_dict({"name": "imported", "keys": {"radar": "adc"}})  # provenance only
    assert check_scene_dict(SCENE) == SCENE
    task = dict(SCENE, radar_mount=_mount(), task_walls=["wall_x"], target="pole")
    assert check_scene_dict(task) == task
    assert Scene.from_dict(task).radar_mount.translation.shape == (3,)
    with pytest.raises(ValueError, match="got 2 and 4 numbers"):
        Scene.from_dict(dict(task, radar_mount=_mount(translation=[0.1, 0.0])))


# --- rows 1 and 7: the CLI on a bag whose stored JSON is bad ----------------------------------


@pytest.fixture(scope="module")
def wall_bag(tmp_path_factory):
    return simulate_bag(tmp_path_factory.mktemp("json") / "wall", "wall", 2, seed=3)


def _two_element_mount_scene(bag) -> str:
    with RadarBagReader(bag) as reader:
        scene = dict(reader.scene)
    scene["radar_mount"] = dict(scene["radar_mount"], translation=[0.12, 0.0])
    return json.dumps(scene)


FORGERIES = {
    "deep_scene": ("/scene", lambda bag: DEEP_OBJECT, "nested 100001 levels deep"),
    "deep_config": ("/radar/config", lambda bag: DEEP_OBJECT, "nested 100001 levels deep"),
    "mount_2": ("/scene", _two_element_mount_scene, "radar_mount needs translation [x, y, z]"),
}


@pytest.fixture(scope="module")
def forged_bags(wall_bag, tmp_path_factory):
    root = tmp_path_factory.mktemp("forged")
    return {
        name: forge_texts(wall_bag, root / name, {topic: make(wall_bag)})
        for name, (topic, make, _words) in FORGERIES.items()
    }


@pytest.mark.parametrize("forgery", sorted(FORGERIES))
def test_reader_names_bag_and_topic(forged_bags, forgery):
    topic, _make, words = FORGERIES[forgery]
    bag = forged_bags[forgery]
    with pytest.raises(BagError, match=f"^{bag}: {topic}: ") as info:
        RadarBagReader(bag)
    assert words in str(info.value)


@pytest.mark.parametrize("command", ["info", "evaluate", "pipeline"])
@pytest.mark.parametrize("forgery", sorted(FORGERIES))
def test_cli_gives_one_line_naming_bag_and_topic(forged_bags, tmp_path, capsys, command, forgery):
    topic, _make, words = FORGERIES[forgery]
    bag = forged_bags[forgery]
    extra = {
        "info": [],
        "evaluate": ["--out", tmp_path / "out", "--quiet"],
        "pipeline": ["--model", "none", "--quiet", "--timeout", "60"],
    }[command]
    rc, _out, err = run_cli(capsys, command, bag, *extra)
    line = assert_one_line_error(rc, err, f"{bag}: {topic}: ", words)
    assert line.startswith(f"radar-repr: error: {bag}: {topic}: "), line
    assert not os.path.exists(tmp_path / "out")
