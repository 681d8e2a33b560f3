"""Write docs/foxglove_layout.json, the Foxglove layout of a drill's live view and drill.mcap.

Run: ``.venv/bin/python docs/make_foxglove_layout.py`` (built with ``foxglove.layouts`` of
foxglove-sdk; the panels' topics are those of ``groundstation.foxglove.render``).
"""

from __future__ import annotations

import json
from pathlib import Path

import foxglove.layouts as fl

from groundstation.protocol import keys

OUT = Path(__file__).resolve().parent / "foxglove_layout.json"


def layout() -> fl.Layout:
    """3-D scene following world | Map of every /location/*; Plot of lambda_2 TRUE and
    BELIEVED | Log of /log | Raw Messages of the UAV team's plan records."""
    three_d = fl.ThreeDeePanel(title="Scene (believed, true ghosts, links)", config=fl.ThreeDeeConfig(
        follow_tf="world", fixed_frame="world", follow_mode="follow-none",
        topics={"/scene": fl.BaseRendererSceneUpdateTopicSettings(visible=True)}))
    map_panel = fl.MapPanel(title="Map (LocationFix per vehicle)", config=fl.MapConfig(
        follow_topic="/location/uav1", zoom_level=20.0))
    plot = fl.PlotPanel(title="lambda_2", config=fl.PlotConfig(
        paths=[fl.PlotSeries(value="/lambda2.true", id="true"),
               fl.PlotSeries(value="/lambda2.believed", id="believed")],
        show_legend=True, y_axis_label="lambda_2"))
    log = fl.LogPanel(title="Alerts and process events", config=fl.LogConfig(
        topic_to_render="/log", show_name=False))
    raw = fl.RawMessagesPanel(title="UAV plan records", config=fl.RawMessagesConfig(
        topic_path=keys.plan_key("uav")))
    return fl.Layout(content=fl.SplitContainer(direction="column", items=[
        fl.SplitItem(proportion=3, content=fl.SplitContainer(direction="row", items=[
            fl.SplitItem(proportion=2, content=three_d), fl.SplitItem(content=map_panel)])),
        fl.SplitItem(proportion=2, content=fl.SplitContainer(direction="row", items=[
            fl.SplitItem(content=plot), fl.SplitItem(content=log),
            fl.SplitItem(content=raw)]))]))


def main() -> None:
    OUT.write_text(json.dumps(json.loads(layout().to_json()), indent=1) + "\n")
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
