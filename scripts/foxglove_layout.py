#!/usr/bin/env python3
"""Write the Foxglove layout of a run (docs/foxglove/bci_run.json) with foxglove-sdk's layouts.

    python scripts/foxglove_layout.py            # -> docs/foxglove/bci_run.json
    python scripts/foxglove_layout.py --check    # exit 1 if the file in the repo is out of date

The layout shows the arm moving (its URDF from `robot_description`, driven by
`joint_states`) among the `scene` boxes, the SPL and label curves, and the query / feedback
/ phase timeline. TOPIC_PATHS lists every message path it reads; tests/test_graph.py checks
each one against a real run's MCAP.
"""
import argparse
import pathlib
import sys

from workspace import HelpFormatter, reenter

if __name__ == "__main__":  # imported (by its test), it is in the workspace already
    reenter(__file__)

import foxglove.layouts as fl  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parent.parent
OUT = ROOT / "docs" / "foxglove" / "bci_run.json"
NS = "/bci"

SPL = [(f'{NS}/eval{{policy_id=="hf"}}.spl', "pi_HF SPL"), (f'{NS}/eval{{policy_id=="rl"}}.spl', "pi_RL SPL")]
LABELS = [(f"{NS}/hf/stats.labels", "labels"), (f"{NS}/hf/stats.purified_size", "B_PB size"),
          (f"{NS}/arbiter/stats.queries", "queries")]
PURITY = [(f"{NS}/hf/stats.purified_accuracy", "B_PB accuracy"), (f"{NS}/hf/stats.label_accuracy", "label accuracy")]
TIMELINE = [(f"{NS}/phase.phase", "phase"), (f"{NS}/query.action", "queried action"),
            (f"{NS}/feedback.label", "feedback label")]
TOPIC_PATHS = [path for path, _ in SPL + LABELS + PURITY + TIMELINE]
SCENE_TOPICS = (f"{NS}/robot_description", f"{NS}/joint_states", f"{NS}/scene")
CAMERA_TOPIC = f"{NS}/camera/image/compressed"  # with launch.py --camera-rate


def plot(title: str, series, y_label: str) -> fl.PlotPanel:
    return fl.PlotPanel(title=title, config=fl.PlotConfig(
        paths=[fl.PlotSeries(value=path, label=label, timestamp_method="receiveTime") for path, label in series],
        show_legend=True, legend_display="top", y_axis_label=y_label))


def layout() -> fl.Layout:
    arm = fl.ThreeDeePanel(title="arm, wall and goal", config=fl.ThreeDeeConfig(
        fixed_frame="world", follow_tf="world",
        camera_state=fl.ThreeDeeCameraState(distance=2.2, phi=55.0, theta_offset=-60.0, target=(0.4, 0.0, 0.3),
                                            perspective=True),
        layers={
            "grid": fl.BaseRendererGridLayerSettings(instance_id="grid", label="floor", frame_id="world", size=2.0,
                                                     divisions=20),
            "arm": fl.BaseRendererUrdfLayerSettings(instance_id="arm", label="xArm6", source_type="topic",
                                                    topic=SCENE_TOPICS[0], control_mode="jointStates",
                                                    joint_states_topic=SCENE_TOPICS[1]),
        },
        topics={SCENE_TOPICS[2]: fl.BaseRendererRosMarkerTopicSettings(visible=True)}))
    camera = fl.ImagePanel(title="the subject's view (--camera-rate)", config=fl.ImageConfig(
        image_mode=fl.ImageModeConfig(image_topic=CAMERA_TOPIC, image_schema_name="sensor_msgs/msg/CompressedImage")))
    timeline = fl.StateTransitionsPanel(title="phase, queries and feedback", config=fl.StateTransitionsConfig(
        paths=[fl.StateTransitionsSeries(value=path, label=label, timestamp_method="receiveTime")
               for path, label in TIMELINE], show_points=True))
    curves = fl.SplitContainer(direction="column", items=[
        fl.SplitItem(proportion=1, content=plot("greedy SPL over the start set", SPL, "SPL")),
        fl.SplitItem(proportion=1, content=plot("labels, queries and the purified buffer", LABELS, "count")),
        fl.SplitItem(proportion=1, content=plot("labels and purified buffer vs ground truth", PURITY, "accuracy")),
    ])
    left = fl.SplitContainer(direction="column", items=[
        fl.SplitItem(proportion=3, content=fl.SplitContainer(direction="row", items=[
            fl.SplitItem(proportion=3, content=arm), fl.SplitItem(proportion=2, content=camera)])),
        fl.SplitItem(proportion=1, content=timeline)])
    return fl.Layout(content=fl.SplitContainer(direction="row", items=[
        fl.SplitItem(proportion=3, content=left), fl.SplitItem(proportion=2, content=curves)]))


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=HelpFormatter)
    p.add_argument("--check", action="store_true", help="compare with the file in the repo instead of writing it")
    args = p.parse_args()
    text = layout().to_json() + "\n"
    if args.check:
        if not OUT.exists() or OUT.read_text() != text:
            print(f"{OUT.relative_to(ROOT)} is out of date: run python scripts/foxglove_layout.py", file=sys.stderr)
            return 1
        return 0
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(text)
    print(f"wrote {OUT.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
