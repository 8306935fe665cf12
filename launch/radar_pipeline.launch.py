"""Launch the radar_repr_ros graph on a ROS 2 Jazzy install (``launch``/``launch_ros`` from apt).

    ros2 launch radar_repr_ros radar_pipeline.launch.py bags:="['bags/wall_demo']" model:=rd \
        evaluation:=true report_dir:=reports/pipeline

Same nodes and parameters as ``radar-repr pipeline`` (which runs them without ``launch``).  Each
node first loads its shipped parameter file (share/radar_repr_ros/params/<node>.yaml), then the
values below.  Live use on a drone: ``evaluation:=false`` and leave out replay/evaluator (drivers
publish /radar/adc and /radar/config themselves).
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch.actions import DeclareLaunchArgument
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue

from launch import LaunchDescription

ARGUMENTS = {
    "bags": ("['bags/wall_demo']", "bags to replay (YAML list)"),
    "model": ("rd", "learned row: rd, ra, chirp or chirp_fft"),
    "learned": ("RDVAE", "Table II row name of the model: RDVAE, RAVAE, CVAE or CVAE+FFT"),
    "encoder_weights": ("", "encoder weights file ('' = shipped)"),
    "heads_weights": ("", "heads weights file ('' = shipped)"),
    "rate": ("0.0", "replay speed (1 = recorded 5 Hz; 0 = as fast as the graph keeps up)"),
    "evaluation": ("true", "lossless evaluation QoS and flow control"),
    "report_dir": ("reports/pipeline", "where the evaluator writes its report"),
    "use_sim_time": ("false", "nodes follow /clock from the replay"),
    "replay": ("true", "start replay_node"),
    "evaluate": ("true", "start evaluator_node"),
}


def generate_launch_description():
    share = get_package_share_directory("radar_repr_ros")
    arg = {name: LaunchConfiguration(name) for name in ARGUMENTS}
    evaluation = ParameterValue(arg["evaluation"], value_type=bool)
    sim_time = ParameterValue(arg["use_sim_time"], value_type=bool)

    def node(executable, params, condition=None):
        return Node(
            package="radar_repr_ros",
            executable=executable,
            name=executable,
            output="screen",
            parameters=[os.path.join(share, "params", f"{executable}.yaml"), params],
            condition=condition,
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
                    "rate": ParameterValue(arg["rate"], value_type=float),
                    "evaluation": evaluation,
                    "use_sim_time": False,
                },
                IfCondition(arg["replay"]),
            ),
            node("dsp_node", {"evaluation": evaluation, "use_sim_time": sim_time}),
            node(
                "encoder_node",
                {
                    "model": arg["model"],
                    "weights": arg["encoder_weights"],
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
                    "learned": arg["learned"],
                    "report_dir": arg["report_dir"],
                    "evaluation": evaluation,
                    "use_sim_time": sim_time,
                },
                IfCondition(arg["evaluate"]),
            ),
        ]
    )
