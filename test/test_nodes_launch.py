"""launch/radar_pipeline.launch.py, checked by parsing (launch/launch_ros are not on PyPI): it
starts only executables that setup.py installs, with only parameters that the nodes declare, and
the shipped YAML parameter files hold exactly the declared parameters with their defaults."""

import ast
from pathlib import Path

import pytest
import yaml
from helpers.graph import isolate_ros_domain
from helpers.package import setup_nodes

ROOT = Path(__file__).resolve().parents[1]
# A DDS domain of our own (the nodes are created, never connected, but stay off other sessions'
# graph).
isolate_ros_domain()
LAUNCH = ROOT / "launch" / "radar_pipeline.launch.py"
#: both tests create every node (in one Context) to read the parameters it declares
pytestmark = pytest.mark.ros


def _setup_nodes():
    return set(setup_nodes())


def _launched():
    """{executable: set of parameter names} from the node(...) calls of the launch file."""
    tree = ast.parse(LAUNCH.read_text())
    found = {}
    for call in ast.walk(tree):
        if isinstance(call, ast.Call) and getattr(call.func, "id", "") == "node":
            exe = ast.literal_eval(call.args[0])
            found[exe] = {ast.literal_eval(k) for k in call.args[1].keys}
    return found


def _declared():
    """{node: {parameter: default}} as the nodes declare them (tiny weights for encoder/task)."""
    rclpy = pytest.importorskip("rclpy")
    import importlib
    import tempfile

    from rclpy.parameter import Parameter

    from radar_repr_ros.models.testing import tiny_weights
    from radar_repr_ros.nodes.graph import MODULES
    from radar_repr_ros.rows import DEFAULT_KIND

    enc, heads = tiny_weights(tempfile.mkdtemp(), DEFAULT_KIND)
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    out = {}
    try:
        for name, cls in MODULES.items():
            over = {"encoder_node": enc, "task_node": heads}.get(name)
            overrides = [Parameter("weights", value=str(over))] if over else []
            if name == "viz_node":  # any free port: two test runs on one host must not collide
                overrides = [Parameter("port", value=0)]
            node = getattr(importlib.import_module(f"radar_repr_ros.nodes.{name}"), cls)(
                context=ctx, parameter_overrides=overrides
            )
            out[name] = {
                p: node.get_parameter(p).value
                for p in node._parameters
                if p != "start_type_description_service"
            }
            if over:
                out[name]["weights"] = ""
            if name == "viz_node":
                out[name]["port"] = 8765
            node.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)
    return out


def test_launch_file_names_only_installed_executables_and_declared_parameters():
    launched = _launched()
    assert set(launched) == _setup_nodes()
    declared = _declared()
    for exe, params in launched.items():
        assert params <= set(declared[exe]), (exe, params - set(declared[exe]))
    assert "bags" in launched["replay_node"] and "model" in launched["encoder_node"]


def test_shipped_parameter_files_match_the_declared_defaults():
    declared = _declared()
    for name, params in declared.items():
        data = yaml.safe_load((ROOT / "params" / f"{name}.yaml").read_text())
        # keyed for any namespace (a params file keyed `dsp_node:` is ignored under /drone1)
        assert list(data) == [f"/**/{name}"]
        assert data[f"/**/{name}"]["ros__parameters"] == params, name


def test_shipped_parameter_files_run_one_model():
    """Started node by node with the shipped files, the graph is one model: encoder, heads and
    view run rows.DEFAULT_KIND and the evaluator labels its estimates with that model's row
    (``learned: RDVAE`` labelled RD+RAVAE's estimates "RDVAE", issue 32).  Before: assert
    'RDVAE' == 'RD+RAVAE'."""
    from radar_repr_ros.rows import DEFAULT_KIND, ROWS

    files = {
        name: yaml.safe_load((ROOT / "params" / f"{name}.yaml").read_text())[f"/**/{name}"][
            "ros__parameters"
        ]
        for name in ("encoder_node", "task_node", "viz_node", "evaluator_node")
    }
    models = {name: files[name]["model"] for name in ("encoder_node", "task_node", "viz_node")}
    assert set(models.values()) == {DEFAULT_KIND}, models
    assert files["evaluator_node"]["learned"] == ROWS[DEFAULT_KIND]
    # the code's defaults say the same (the params files are the defaults, test above)
    declared = _declared()
    assert declared["evaluator_node"]["learned"] == ROWS[declared["task_node"]["model"]]
    assert declared["encoder_node"]["model"] == declared["task_node"]["model"]


def _module_constant(name):
    tree = ast.parse(LAUNCH.read_text())
    for node in tree.body:
        if isinstance(node, ast.Assign) and any(
            getattr(t, "id", "") == name for t in node.targets
        ):
            return ast.literal_eval(node.value)
    raise AssertionError(f"no {name} in the launch file")


def test_launch_defaults_point_at_the_demo_bags_and_learned_follows_model():
    """The issue's user found `bags:=['bags/wall_demo']` (a bag that never exists) and had to
    match `learned` to `model` by hand.  The default now names the demo bag that
    scripts/demo.sh simulates, and the evaluator's row is derived from the model: the launch
    file's copy of the rows is the package's, and its expression (evaluated here the way
    PythonExpression will, with the arguments substituted) gives each model's row."""
    from radar_repr_ros.rows import ROWS

    args = _module_constant("ARGUMENTS")
    assert args["bags"][0] == "['bags/demo_wall']"
    from radar_repr_ros.cli.demo import DEMO_BAGS

    assert "demo_wall" in DEMO_BAGS  # what scripts/demo.sh simulates into bags/
    assert args["learned"][0] == "" and args["log_level"][0] == "info"
    rows = _module_constant("ROWS")
    assert rows == ROWS
    for model, row in ROWS.items():
        expr = "'" + "" + "' or " + repr(rows) + ".get('" + model + "', '')"
        assert eval(expr) == row  # the launch file's own expression
    assert eval("'CVAE' or " + repr(rows) + ".get('rd', '')") == "CVAE"
    text = LAUNCH.read_text()
    assert "on_exit=Shutdown(" in text and '"exit_on_done": evaluation' in text
    # the encoder's runtime: torch in evaluation mode (the report equals offline evaluate's),
    # auto live (no torch in the node); a given runtime wins
    assert args["encoder_runtime"][0] == ""
    for given, mode, want in (
        ("", "evaluation", "torch"),
        ("", "live", "auto"),
        ("onnx", "evaluation", "onnx"),
    ):
        expr = "'" + given + "' or ('torch' if '" + mode + "' == 'evaluation' else 'auto')"
        assert eval(expr) == want
    assert '"runtime": runtime' in text
