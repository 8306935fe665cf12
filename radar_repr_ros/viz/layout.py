"""The shipped Foxglove layout (``foxglove/radar_repr.json``, installed to
``share/radar_repr_ros/foxglove/``), built with the Foxglove SDK's layout classes.

Panels, left to right: the RD and RA map images with the estimates marked (learned red,
classical blue, truth white); the 3-D scene (walls, corner reflector, drone and radar frames,
CFAR detections, the estimates) above the latent bar chart and the running Table II; the four
Fig. 6-style traces of estimate against truth.

``python -m radar_repr_ros.viz.layout`` rewrites the file; a test checks that the shipped file
equals :func:`layout_json` and that every topic it names is one the view serves (or, for a bag
opened directly, one the bag records).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from .. import interfaces as itf
from ..tasks.ground_truth import TASK_UNITS, TASKS
from .view import COLOURS, MAP_TOPICS, estimate_topic

LAYOUT_FILE = Path(__file__).resolve().parents[2] / "foxglove" / "radar_repr.json"

TASK_TITLES = {
    "distance": "(i) distance to the wall",
    "velocity": "(ii) forward velocity",
    "target_distance": "(iii) distance to the reflector",
    "target_angle": "(iv) angle to the reflector",
}
SERIES_LABELS = {"learned": "learned", "classical": "classical (radar)", "truth": "MOCAP truth"}


def _hex(rgb: tuple[float, float, float]) -> str:
    return "#" + "".join(f"{round(255 * c):02x}" for c in rgb)


def build_layout():
    """The layout as a ``foxglove.layouts.Layout``."""
    import foxglove.layouts as fl

    def image(kind: str, title: str):
        topic = MAP_TOPICS[kind]
        return fl.ImagePanel(
            title=title,
            config=fl.ImageConfig(
                image_mode=fl.ImageModeConfig(
                    image_topic=topic,
                    annotations={f"{topic}/annotations": fl.ImageAnnotationSettings(visible=True)},
                    synchronize=False,
                )
            ),
        )

    def trace(task: str):
        return fl.PlotPanel(
            title=f"{TASK_TITLES[task]} ({TASK_UNITS[task]})",
            config=fl.PlotConfig(
                paths=[
                    fl.PlotSeries(
                        value=f"{estimate_topic(method, task)}.value",
                        label=SERIES_LABELS[method],
                        color=_hex(COLOURS[method]) if method != "truth" else "#222222",
                        show_line=True,
                        line_style="dashed" if method == "truth" else "solid",
                        timestamp_method="receiveTime",
                    )
                    for method in ("truth", "learned", "classical")
                ],
                x_axis_val="timestamp",
                time_window_mode="sliding",
                following_view_width=30.0,
                show_legend=True,
                legend_display="floating",
                y_axis_label=TASK_UNITS[task],
            ),
        )

    scene_3d = fl.ThreeDeePanel(
        title="scene (mocap): walls, reflector, drone, detections, estimates",
        config=fl.ThreeDeeConfig(
            fixed_frame=itf.MOCAP_FRAME_ID,
            follow_tf=itf.BASE_FRAME_ID,
            topics={
                "/viz/scene": fl.BaseRendererSceneUpdateTopicSettings(visible=True),
                "/viz/estimates_3d": fl.BaseRendererSceneUpdateTopicSettings(visible=True),
                "/viz/detections": fl.BaseRendererPointCloudTopicSettings(
                    visible=True, point_size=6.0, color_field="snr"
                ),
                # what a bag opened directly has: the MOCAP pose (the view sends it as /viz/tf)
                itf.TOPIC_POSE: fl.BaseRendererPoseTopicSettings(visible=True),
            },
        ),
    )
    latent = fl.PlotPanel(
        title="latent on /radar/latent: mean and std per dimension",
        config=fl.PlotConfig(
            paths=[
                fl.PlotSeries(value="/viz/latent.mean[:]", label="mean", color="#d62728"),
                fl.PlotSeries(value="/viz/latent.std[:]", label="std", color="#7f7f7f"),
            ],
            x_axis_val="index",
            show_legend=True,
            legend_display="floating",
            x_axis_label="latent dimension",
        ),
    )
    metrics = fl.TablePanel(
        title="running Table II (evaluator): RMSE, median, IQR",
        config=fl.TableConfig(topic_path="/viz/metrics.table"),
    )

    def column(*panels, proportions=None):
        props = proportions or [1] * len(panels)
        return fl.SplitContainer(
            direction="column",
            items=[
                fl.SplitItem(proportion=p, content=c) for p, c in zip(props, panels, strict=True)
            ],
        )

    return fl.Layout(
        content=fl.SplitContainer(
            direction="row",
            items=[
                fl.SplitItem(
                    proportion=1.0,
                    content=column(
                        image("rd", "range-Doppler (dB): range up, velocity across"),
                        image("ra", "range-azimuth, Capon (dB): range up, left is left"),
                    ),
                ),
                fl.SplitItem(
                    proportion=1.3,
                    content=column(scene_3d, latent, metrics, proportions=[2.2, 1.0, 1.0]),
                ),
                fl.SplitItem(proportion=1.2, content=column(*[trace(t) for t in TASKS])),
            ],
        )
    )


def layout_json() -> str:
    """The layout file's text (indented JSON, newline-terminated)."""
    return json.dumps(json.loads(build_layout().to_json()), indent=2) + "\n"


def layout_topics(layout: dict) -> set[str]:
    """Every topic a layout dict names (image, annotation, 3-D, plot and table topics)."""
    found: set[str] = set()

    def walk(node):
        if isinstance(node, dict):
            for key, value in node.items():
                if key in ("imageTopic", "topicPath", "value") and isinstance(value, str):
                    found.add(value.split(".")[0])
                elif key in ("topics", "annotations") and isinstance(value, dict):
                    found.update(value)
                walk(value)
        elif isinstance(node, list):
            for item in node:
                walk(item)

    walk(layout)
    return {t for t in found if t.startswith("/")}


def main(argv: list[str] | None = None) -> int:
    path = Path((argv or sys.argv[1:] or [str(LAYOUT_FILE)])[0])
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(layout_json())
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
