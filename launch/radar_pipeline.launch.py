"""Launch the radar_repr_ros graph on a ROS 2 Jazzy install (``launch``/``launch_ros`` from apt).

    ros2 launch radar_repr_ros radar_pipeline.launch.py bags:="['bags/demo_wall']" model:=rd \
        report_dir:=reports/pipeline log_level:=info
    ros2 launch radar_repr_ros radar_pipeline.launch.py mode:=live namespace:=/drone1 \
        frame_prefix:=drone1/

Same nodes and parameters as ``radar-repr pipeline`` (which runs them without ``launch``).  Each
node first loads its shipped parameter file (share/radar_repr_ros/params/<node>.yaml), then the
values below.  ``learned`` follows ``model`` unless given.  Two modes:

* ``mode:=evaluation`` (the default): lossless QoS and flow control, the replay as fast as the
  graph keeps up (``rate`` 0); the evaluator stops once its report is written and the whole
  launch shuts down with it.
* ``mode:=live``: REP 2003 sensor QoS, the replay at the recorded 5 Hz (``rate`` 1), running
  until Ctrl-C; the evaluator keeps running metrics on /diagnostics.  On a drone, leave out
  replay and evaluator (``replay:=false evaluate:=false``): drivers publish radar/adc and
  radar/config themselves.

``view:=true`` adds ``viz_node``: open ``ws://localhost:8765`` in Foxglove and import
``share/radar_repr_ros/foxglove/radar_repr.json``; the DSP then also computes its CFAR
detections, which the view shows.

``capture:=true cfg_file:=... cli_port:=/dev/ttyACM0`` runs ``capture_node`` (the radar live
through a DCA1000EVM, docs/capture.md) instead of the replay; add ``mode:=live evaluate:=false``.

``record:=true record_out:=flights/f1`` adds ``recorder_node``: radar/adc, radar/config,
/mocap/pose and /tf_static into one bag for ``radar-repr train`` (written when complete).

``namespace:=/drone1`` puts every node, and so every topic but /clock, /tf_static and
/diagnostics, under /drone1; ``frame_prefix:=drone1/`` gives the replay's frames a prefix.
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch.actions import DeclareLaunchArgument, Shutdown
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration, PythonExpression
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue

from launch import LaunchDescription

ARGUMENTS = {
    "bags": ("['bags/demo_wall']", "bags to replay (YAML list; bash scripts/demo.sh makes them)"),
    "model": ("rd_ra", "learned row: rd_ra (default), rd, ra, chirp or chirp_fft"),
    "learned": ("", "Table II row name of the estimates ('' = the row of model)"),
    "encoder_weights": ("", "encoder weights file ('' = shipped; .safetensors or .onnx)"),
    "encoder_runtime": (
        "",
        "auto (ONNX Runtime on the shipped weights' export, no torch in the node), torch "
        "(bit-identical to radar-repr evaluate) or onnx; '' = torch in evaluation mode, auto live",
    ),
    "heads_weights": ("", "heads weights file ('' = shipped)"),
    "mode": ("evaluation", "evaluation (lossless, report, then shut down) or live (5 Hz)"),
    "rate": (
        "",
        "replay speed (1 = recorded 5 Hz; 0 = as fast as the graph keeps up; '' = 0 in "
        "evaluation mode, 1 live)",
    ),
    "namespace": ("", "ROS namespace of every node, e.g. /drone1 ('' = root)"),
    "frame_prefix": ("", "prefix of the replayed frame ids, e.g. drone1/"),
    "report_dir": ("reports/pipeline", "where the evaluator writes its report"),
    "use_sim_time": ("false", "nodes follow /clock from the replay"),
    "replay": ("true", "start replay_node (unless capture:=true)"),
    "capture": ("false", "start capture_node (a live IWR1443 + DCA1000) instead of the replay"),
    "cfg_file": ("", "capture: the radar's TI .cfg (e.g. share/radar_repr_ros/configs/...)"),
    "cli_port": ("", "capture: the radar's CLI UART, e.g. /dev/ttyACM0 ('' = not configured)"),
    "evaluate": ("true", "start evaluator_node"),
    "log_level": ("info", "log level of every node: debug, info, warn, error or fatal"),
    "view": ("false", "start viz_node: a Foxglove WebSocket server (the layout: foxglove/)"),
    "view_port": ("8765", "port of the viz_node server (localhost only)"),
    "record": ("false", "start recorder_node: the live topics into a bag (docs/capture.md)"),
    "record_out": ("", "record: the bag to write ('' = recording_<date_time> in the cwd)"),
}

#: Table II row of each model kind (radar_repr_ros.rows.ROWS; the launch file stays import-free)
ROWS = {
    "rd": "RDVAE",
    "ra": "RAVAE",
    "chirp": "CVAE",
    "chirp_fft": "CVAE+FFT",
    "rd_ra": "RD+RAVAE",
}


def generate_launch_description():
    share = get_package_share_directory("radar_repr_ros")
    arg = {name: LaunchConfiguration(name) for name in ARGUMENTS}
    # a mode other than these two stops the launch with a KeyError naming it
    evaluation = ParameterValue(
        PythonExpression(["{'evaluation': True, 'live': False}['", arg["mode"], "']"]),
        value_type=bool,
    )
    rate = PythonExpression(
        ["float('", arg["rate"], "' or (0.0 if '", arg["mode"], "' == 'evaluation' else 1.0))"]
    )
    sim_time = ParameterValue(arg["use_sim_time"], value_type=bool)
    # evaluation compares with offline `radar-repr evaluate`, which runs torch; live saves memory
    runtime = PythonExpression(
        [
            "'",
            arg["encoder_runtime"],
            "' or ('torch' if '",
            arg["mode"],
            "' == 'evaluation' else 'auto')",
        ]
    )

    # learned = the given row, or the row of the model
    learned = PythonExpression(
        ["'", arg["learned"], "' or ", repr(ROWS), ".get('", arg["model"], "', '')"]
    )

    def node(executable, params, condition=None, on_exit=None):
        return Node(
            package="radar_repr_ros",
            executable=executable,
            name=executable,
            namespace=arg["namespace"],
            output="screen",
            parameters=[os.path.join(share, "params", f"{executable}.yaml"), params],
            ros_arguments=["--log-level", arg["log_level"]],
            condition=condition,
            on_exit=on_exit,
        )

    return LaunchDescription(
        [
            *[
                DeclareLaunchArgument(name, default_value=default, description=text)
                for name, (default, text) in ARGUMENTS.items()
            ],
            node(
                "replay_node",
                {
                    "bags": ParameterValue(arg["bags"], value_type=list[str]),
                    "rate": ParameterValue(rate, value_type=float),
                    "frame_prefix": arg["frame_prefix"],
                    "evaluation": evaluation,
                    "use_sim_time": False,
                },
                IfCondition(
                    PythonExpression(
                        ["'", arg["replay"], "' == 'true' and '", arg["capture"], "' != 'true'"]
                    )
                ),
            ),
            node(
                "capture_node",
                {
                    "cfg_file": arg["cfg_file"],
                    "cli_port": arg["cli_port"],
                    "frame_prefix": arg["frame_prefix"],
                },
                IfCondition(arg["capture"]),
            ),
            node(
                "dsp_node",
                {
                    "evaluation": evaluation,
                    "detections": ParameterValue(arg["view"], value_type=bool),
                    "use_sim_time": sim_time,
                },
            ),
            node(
                "encoder_node",
                {
                    "model": arg["model"],
                    "weights": arg["encoder_weights"],
                    "runtime": runtime,
                    "evaluation": evaluation,
                    "use_sim_time": sim_time,
                },
            ),
            node(
                "task_node",
                {
                    "model": arg["model"],
                    "weights": arg["heads_weights"],
                    "evaluation": evaluation,
                    "use_sim_time": sim_time,
                },
            ),
            node("baseline_node", {"evaluation": evaluation, "use_sim_time": sim_time}),
            node(
                "evaluator_node",
                {
                    "learned": learned,
                    "report_dir": arg["report_dir"],
                    "evaluation": evaluation,
                    # evaluation mode: stop once the report is written, and the launch with it
                    "exit_on_done": evaluation,
                    "use_sim_time": sim_time,
                },
                IfCondition(arg["evaluate"]),
                on_exit=Shutdown(reason="evaluator_node finished"),
            ),
            node(
                "viz_node",
                {
                    "model": arg["model"],
                    "port": ParameterValue(arg["view_port"], value_type=int),
                    "frame_prefix": arg["frame_prefix"],
                    "use_sim_time": sim_time,
                },
                IfCondition(arg["view"]),
            ),
            node(
                "recorder_node",
                {"out": arg["record_out"], "frame_prefix": arg["frame_prefix"]},
                IfCondition(arg["record"]),
            ),
        ]
    )
