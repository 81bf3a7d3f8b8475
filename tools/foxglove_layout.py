"""Write docs/foxglove-layout.json, the Foxglove layout shipped with the rig, built with the foxglove-sdk's
layout classes (foxglove.layouts): the 3D world (grid frame, the Q grid coloured by max Q, the robot, the
paths), the per-episode and per-evaluation curves, the rig's log and the events.

    .venv/bin/python tools/foxglove_layout.py      # rewrites docs/foxglove-layout.json
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import foxglove.layouts as fl

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from rig.log import channels as M  # noqa: E402
from rig.log import foxglove_mirror as FX  # noqa: E402

OUT = ROOT / "docs" / "foxglove-layout.json"


def against_episode(topic: str, field: str, series: list, y_label: str) -> fl.PlotConfig:
    """A plot whose x axis is the learning episode (the topic's own field), with both axes named."""
    return fl.PlotConfig(paths=series, x_axis_val="custom", x_axis_path=fl.PlotXAxisPath(value=f"{topic}.{field}",
                                                                                         enabled=True),
                         x_axis_label="learning episode", y_axis_label=y_label)


def layout() -> fl.Layout:
    world = fl.ThreeDeePanel(title="world", config=fl.ThreeDeeConfig(
        follow_tf=FX.FRAME_GRID,
        topics={
            FX.WORLD: fl.BaseRendererSceneUpdateTopicSettings(visible=True),
            FX.ROBOT_POSE: fl.BaseRendererPoseTopicSettings(visible=True),
            FX.PATH_LEARN: fl.BaseRendererPosesTopicSettings(visible=True),
            FX.PATH_EVALUATION: fl.BaseRendererPosesTopicSettings(visible=True),
            FX.Q_GRID: fl.BaseRendererGridTopicSettings(visible=True, color_mode="colormap", color_field="max_q",
                                                        color_map="turbo"),
        }))
    # every plot against the learning episode (the paper's figures), not the log's time
    per_episode = fl.PlotPanel(title="per learning episode", config=against_episode(M.EPISODE_SUMMARY.topic, "episode", [
        fl.PlotSeries(value=f"{M.EPISODE_SUMMARY.topic}.reward_sum", label="reward"),
        fl.PlotSeries(value=f"{M.EPISODE_SUMMARY.topic}.collisions", label="collisions"),
    ], "reward, collisions"))
    steps = fl.PlotPanel(title="steps per episode", config=against_episode(M.EPISODE_SUMMARY.topic, "episode", [
        fl.PlotSeries(value=f"{M.EPISODE_SUMMARY.topic}.steps", label="steps"),
    ], "steps"))
    evaluation = fl.PlotPanel(title="greedy evaluation", config=against_episode(M.EVALUATION.topic, "after_episode", [
        fl.PlotSeries(value=f"{M.EVALUATION.topic}.path_length", label="path length"),
        fl.PlotSeries(value=f"{M.EVALUATION.topic}.shortest_path_length", label="shortest"),
    ], "moves"))
    events = fl.LogPanel(title="power events and verdicts", config=fl.LogConfig(topic_to_render=FX.EVENTS))
    rig_log = fl.LogPanel(title="rig log", config=fl.LogConfig(topic_to_render=M.RIG_LOG.topic))
    curves = fl.SplitContainer(direction="column", items=[
        fl.SplitItem(content=per_episode), fl.SplitItem(content=steps), fl.SplitItem(content=evaluation)])
    logs = fl.SplitContainer(direction="row", items=[fl.SplitItem(content=rig_log), fl.SplitItem(content=events)])
    left = fl.SplitContainer(direction="column", items=[fl.SplitItem(proportion=3, content=world),
                                                        fl.SplitItem(proportion=1, content=logs)])
    return fl.Layout(content=fl.SplitContainer(direction="row", items=[
        fl.SplitItem(proportion=3, content=left), fl.SplitItem(proportion=2, content=curves)]))


def main() -> int:
    OUT.write_text(json.dumps(json.loads(layout().to_json()), indent=2, sort_keys=True) + "\n")
    print(OUT)
    return 0


if __name__ == "__main__":
    sys.exit(main())
